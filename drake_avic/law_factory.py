"""Task-space control laws (numpy only): errors in, a task-space wrench out.

Every controller kind is one law hosted by `systems.TaskSpaceController`,
which owns the shared machinery (kinematics, dynamics compensation H, the
wrench-to-torque map, limits). `make_control_law` maps `controller.kind` to its law.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

from drake_avic.core.laws.hybrid import (
    ForceGains, HybridForceImpedanceLaw, LawOutput, TaskSpaceState, critical_damping)

if TYPE_CHECKING:
    from drake_avic.core.estimators.forward_model import FixedForwardModel
    from drake_avic.config import Controller


def make_control_law(kind: str, params: Controller, source: str = "<scenario>") -> HybridForceImpedanceLaw:
    """The law of a `controller.kind`, configured from a `config.Controller` (of file `source`)."""
    # The section's ForceGains part (Controller IS-A ForceGains), shared by every law.
    force = {f.name: getattr(params, f.name) for f in dataclasses.fields(ForceGains)}
    if kind == "impedance":
        stiffness = params.stiffness_max if params.impedance_gains == "max" else params.stiffness_free
        return HybridForceImpedanceLaw(stiffness, **force)
    if kind in ("avic", "fixed_gmm"):
        from drake_avic.core.laws.avic import AVICLaw, FixedGMMLaw

        avic = dict(logistic_rate=params.logistic_rate, error_midpoint=params.error_midpoint_N,
                    damping=params.damping_rule, feedforward_direction=params.feedforward_direction,
                    model_params=dataclasses.asdict(params.igmm), **force)
        if kind == "avic":
            return AVICLaw(params.stiffness_free, params.stiffness_max, **avic)
        model = None
        if params.fixed_gmm_log:
            model = fit_fixed_model(params.fixed_gmm_log, params.fixed_gmm_components, source)
        return FixedGMMLaw(params.stiffness_free, params.stiffness_max, fixed_model=model, **avic)
    if kind == "mrac":
        from drake_avic.core.laws.mrac import MRACLaw

        return MRACLaw(params.stiffness_free, omega=params.mrac_omega, zeta=params.mrac_zeta,
                       kp_bounds=(50.0, params.stiffness_max[0]), **force)
    if kind == "aic":
        from drake_avic.core.laws.aic import AICLaw

        return AICLaw(params.stiffness_free, belief_rate=params.aic_belief_rate,
                      action_rate=params.aic_action_rate, **force)
    if kind == "bac":
        from drake_avic.core.laws.bac import BACLaw

        return BACLaw(params.stiffness_free, kappa=params.bac_kappa, stiffness_max=params.stiffness_max, **force)
    raise ValueError(f"controller.kind: unknown kind {kind!r}")


def fit_fixed_model(log_path: str | Path, n_components: int = 5, source: str = "<scenario>") -> FixedForwardModel:
    """The fixed_gmm baseline's model: batch EM on the [S_{t−1}, D_t] rows of a trial's log.

    A log that cannot be read or fitted raises ScenarioError at `controller.fixed_gmm_log`.
    """
    import zipfile

    from drake_avic.core.estimators.forward_model import FixedForwardModel, state_features, training_rows
    from drake_avic.io.results import read_log
    from drake_avic.config import ScenarioError

    try:
        if Path(log_path).is_file() and not zipfile.is_zipfile(log_path):
            raise ValueError("not an .npz archive")
        log = read_log(log_path)
        S = state_features(log["tool_velocity"][:, :3], log["tool_velocity"][:, 3:],
                           log["measured_force"], log["measured_torque"])
        return FixedForwardModel.fit(training_rows(S), n_components)
    except KeyError as e:
        cause = f"the log has no {e.args[0]!r} signal"
    except FileNotFoundError:
        cause = "no such file"
    except (OSError, ValueError, TypeError, AttributeError, IndexError, EOFError, zipfile.BadZipFile) as e:
        cause = str(e) or type(e).__name__
    raise ScenarioError(source, "controller.fixed_gmm_log",
                        f"cannot fit the fixed GMM on {log_path} (expected a trial's log.npz): {cause}")


__all__ = ["HybridForceImpedanceLaw", "LawOutput", "TaskSpaceState", "critical_damping", "make_control_law"]
