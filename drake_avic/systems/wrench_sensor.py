"""WrenchSensor: a force–torque sensor between the flange and the tool.

It reads the plant's reaction force at the flange–tool weld and removes the
tool's weight and inertial load (Newton–Euler on the tool block, `core.tool_load`), leaving the
wrench the environment exerts on the tool. Outputs, world frame:
`force` (N) and `torque` (N·m, about the sensor origin on the tool's top face).
Optional Gaussian noise, injected spikes (for tests of the mode detector)
and a first-order low-pass filter, sampled at `period_s`; the outputs are the sensor's state (a zero-order hold).
`faults` (`core.sensor_faults.SensorFaults`) add a bias and drift, noise bursts, a delay of
whole samples and lost samples (the last one held), in the order that module gives.
`true_wrench` (added) is the same wrench as the physics has it, before any noise, spike, fault
or filter, computed whenever it is read (the loggers read it: `peak_contact_force_N`); zero
before the plant's first step, whose reaction forces are all zero until then.

With a noise std > 0 the sensor has a `noise` input (6, unit-variance Gaussian)
that it scales by the stds: `add_noise_source` connects a Drake `RandomSource`
to it, so the stream is the Context's (seeded with `seed_noise`, or drawn by
`SetRandomContext` in a Monte-Carlo run) and a cloned Context re-runs it.
"""
from __future__ import annotations

import math

import numpy as np
from pydrake.common import RandomDistribution, RandomGenerator
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame, RigidBody
from pydrake.systems.framework import Context, DiagramBuilder, EventStatus, InputPort, LeafSystem, OutputPort
from pydrake.systems.primitives import RandomSource

from drake_avic.core.low_pass import low_pass_alpha, low_pass_into
from drake_avic.core.sensor_faults import SensorFaults
from drake_avic.core.tool_load import environment_wrench_of
from drake_avic.systems.state_outputs import SUCCEEDED, declare_state_outputs


class WrenchSensor(LeafSystem):
    """A force-torque sensor between the flange and the tool: the plant's reaction force at the
    weld less the tool's weight and inertial load, with optional noise, spikes, faults and a
    first-order low-pass filter, sampled at `period_s`.

    Memory: one discrete state group, the outputs [force; torque] (the `signals`, also the
    filter's state), and with a delay fault a second, the delay line; no parameters. The `noise`
    input exists when a noise std or a noise burst is set (`noisy`):

    .. pydrake_system::

        name: WrenchSensor
        input_ports:
        - reaction_forces
        - body_poses
        - body_spatial_velocities
        - body_spatial_accelerations
        - noise (when noisy)
        output_ports:
        - force
        - torque
        - signals
        - true_wrench
    """

    def __init__(self, plant: MultibodyPlant, tool_body: RigidBody, sensor_frame: Frame,
                 period_s: float = 1e-3, force_noise_std: float = 0.0, torque_noise_std: float = 0.0,
                 cutoff_hz: float = 0.0, spike_times_s=(), spike_force_N=(0.0, 0.0, 0.0),
                 spike_duration_s: float = 0.002, faults: SensorFaults | None = None) -> None:
        super().__init__()
        weld = next(plant.get_joint(j) for j in plant.GetJointIndices()
                    if plant.get_joint(j).child_body().index() == tool_body.index())
        self._weld_index = int(weld.index())
        self._body_index = int(tool_body.index())
        X_BS = sensor_frame.GetFixedPoseInBodyFrame()
        self._R_BS, self._p_BS = X_BS.rotation().matrix(), X_BS.translation()
        self._mass = tool_body.default_mass()
        self._p_BoBcm = tool_body.default_com()
        self._I_Bcm = tool_body.default_rotational_inertia().CopyToFullMatrix3()
        self._gravity = plant.gravity_field().gravity_vector()
        self._noise_std = np.array([force_noise_std] * 3 + [torque_noise_std] * 3)
        self._spikes = [(float(t), float(t) + spike_duration_s) for t in spike_times_s]
        self._spike = np.concatenate([np.asarray(spike_force_N, dtype=float), np.zeros(3)])
        self._alpha = low_pass_alpha(cutoff_hz, period_s)
        self.period_s = period_s
        self._faults = faults if faults is not None and faults.any else None
        delay = self._faults.delay_samples(period_s) if self._faults is not None else 0

        self._reaction_port = self.DeclareAbstractInputPort(
            "reaction_forces", plant.get_reaction_forces_output_port().Allocate())
        self._poses_port = self.DeclareAbstractInputPort(
            "body_poses", plant.get_body_poses_output_port().Allocate())
        self._velocities_port = self.DeclareAbstractInputPort(
            "body_spatial_velocities", plant.get_body_spatial_velocities_output_port().Allocate())
        self._accelerations_port = self.DeclareAbstractInputPort(
            "body_spatial_accelerations", plant.get_body_spatial_accelerations_output_port().Allocate())
        self._noise_port = self.DeclareVectorInputPort("noise", 6) if self.noisy else None
        self._state_index, self.signal_slices = declare_state_outputs(self, {"force": 3, "torque": 3})
        # With a delay of d samples: the last d + 1 filtered samples, oldest first (the newest is
        # the filter's state); the output is the oldest.
        self._pipeline = self.DeclareDiscreteState(6 * (delay + 1)) if delay else None
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self.CalcSample)
        self._true_wrench_port = self.DeclareVectorOutputPort(
            "true_wrench", 6, self._calc_true_wrench)

    # --- ports, as pydrake's systems give theirs: each name is declared once, in __init__ ----
    def get_reaction_forces_input_port(self) -> InputPort:
        return self._reaction_port

    def get_body_poses_input_port(self) -> InputPort:
        return self._poses_port

    def get_body_spatial_velocities_input_port(self) -> InputPort:
        return self._velocities_port

    def get_body_spatial_accelerations_input_port(self) -> InputPort:
        return self._accelerations_port

    def get_true_wrench_output_port(self) -> OutputPort:
        """[force; torque] the environment exerts on the tool as the physics has it (no noise,
        spike, fault or filter), world frame, the torque about the sensor origin."""
        return self._true_wrench_port

    def get_noise_input_port(self) -> InputPort:
        """The `noise` input (only `noisy` sensors have one)."""
        if self._noise_port is None:
            raise RuntimeError(f"wrench sensor {self.get_name()!r} has no noise input: it is not noisy")
        return self._noise_port

    @property
    def noisy(self) -> bool:
        """Whether a noise std > 0 or a noise burst (then the `noise` input must be connected)."""
        return bool(self._noise_std.any()) or (self._faults is not None and self._faults.noisy)

    def contact_wrench(self, context) -> np.ndarray:
        """[force, torque about the sensor origin] the environment exerts on the tool, world frame."""
        return self._environment_wrench(context)

    def _environment_wrench(self, context) -> np.ndarray:
        F_CJc_Jc = self._reaction_port.Eval(context)[self._weld_index]
        X_WB = self._poses_port.Eval(context)[self._body_index]
        V_WB = self._velocities_port.Eval(context)[self._body_index]
        A_WB = self._accelerations_port.Eval(context)[self._body_index]
        return environment_wrench_of(X_WB.GetAsMatrix34(), self._R_BS, self._p_BS, self._p_BoBcm, self._I_Bcm,
                                     self._mass, self._gravity, F_CJc_Jc.get_coeffs(), V_WB.get_coeffs(),
                                     A_WB.get_coeffs())

    def _calc_true_wrench(self, context, output) -> None:
        # Before the plant's first step (t = 0) its reaction forces and accelerations are all
        # zero, which would read as the tool's weight pushing up: the physics has reported no
        # force yet, and the output is zero.
        if not self._reaction_port.Eval(context)[self._weld_index].get_coeffs().any():
            output.SetFromVector(np.zeros(6))
            return
        output.SetFromVector(self._environment_wrench(context))

    def CalcSample(self, context, discrete_state) -> EventStatus:
        """One sample; a non-finite wrench raises RuntimeError (the runner records it, the trial fails)."""
        raw = self.contact_wrench(context)
        t = context.get_time()
        if not all(map(math.isfinite, raw.tolist())):
            # Raised, not EventStatus.Failed(self, ...): that crashes pydrake 1.51 from a Python handler.
            raise RuntimeError(f"wrench sensor {self.get_name()!r}: non-finite measured wrench "
                               f"{np.round(raw, 3).tolist()} at t = {t:.3f} s")
        faults = self._faults
        if faults is not None:
            if faults.held(t, int(round(t / self.period_s))):
                return SUCCEEDED          # lost: the state (and output) held
            raw = raw + faults.offset(t)
        if self._noise_port is not None:
            std = self._noise_std if faults is None else self._noise_std + faults.burst_std(t)
            raw = raw + self._noise_port.Eval(context) * std
        if self._spikes and any(a <= t < b for a, b in self._spikes):
            raw = raw + self._spike
        output = discrete_state.get_mutable_value(self._state_index)
        if self._pipeline is None:
            low_pass_into(output, raw, self._alpha)
            return SUCCEEDED
        line = discrete_state.get_mutable_value(self._pipeline)   # the last delay + 1 samples, oldest first
        line[:-6] = line[6:]                  # the oldest out; the newest slot still holds the last sample
        low_pass_into(line[-6:], raw, self._alpha)
        output[:] = line[:6]
        return SUCCEEDED


def add_noise_source(builder: DiagramBuilder, sensor: WrenchSensor) -> RandomSource:
    """A unit Gaussian `RandomSource` (6 outputs, one sample per sensor period) on the sensor's `noise` input.

    Its seed is Context state: set it with `seed_noise`; a diagram's `SetRandomContext`
    (pydrake's `RandomSimulation` / `MonteCarloSimulation`) draws it from the generator.
    """
    source = builder.AddNamedSystem(sensor.get_name() + "_noise", RandomSource(
        RandomDistribution.kGaussian, 6, sensor.period_s))
    builder.Connect(source.get_output_port(), sensor.get_noise_input_port())
    return source


def seed_noise(source: RandomSource, root_context: Context, seed: int) -> None:
    """The noise stream of `seed` in this Context (the same seed, the same stream)."""
    # pydrake binds no set_fixed_seed: the source's seed is the first draw of a generator of `seed`
    # (a uint32: scenario seed + trial - 1 may pass 2^32).
    source.SetRandomContext(source.GetMyMutableContextFromRoot(root_context), RandomGenerator(seed % 2**32))
