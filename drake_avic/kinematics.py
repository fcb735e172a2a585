"""Inverse kinematics for the tool frame (task-space errors: `core.task_space`)."""
from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import MultibodyPlant
from pydrake.solvers import Solve

from drake_avic.arm import TOOL_FRAME
from drake_avic.core.motion.plan import FACING_DOWN_RPY

#: A comfortable elbow-up posture with the flange pointing down; IK's first guess.
NOMINAL_POSTURE = np.array([0.0, 0.6, 0.0, -1.5, 0.0, 1.0, 0.0])


class ToolIK:
    """Joint positions that put the tool frame at a position, facing down.

    Works on an arm-only plant (no scene graph), such as the controller's.
    """

    def __init__(self, plant: MultibodyPlant, tool_frame_name: str = TOOL_FRAME,
                 position_tolerance_m: float = 1e-4, angle_tolerance_rad: float = 1e-3,
                 limit_margin_rad: float = 0.05) -> None:
        self._plant = plant
        self._frame = plant.GetFrameByName(tool_frame_name)
        self._tol_p = position_tolerance_m
        self._tol_R = angle_tolerance_rad
        self._margin = limit_margin_rad
        self._R_down = RotationMatrix(RollPitchYaw(FACING_DOWN_RPY))

    def solve(self, p_W: np.ndarray, q_guess: np.ndarray | None = None) -> np.ndarray | None:
        """q with the tool-frame origin at p_W facing down, or None when unreachable."""
        guesses = [NOMINAL_POSTURE] if q_guess is None else [np.asarray(q_guess), NOMINAL_POSTURE]
        guesses += [NOMINAL_POSTURE + d for d in (np.array([0.8, 0, 0, 0, 0, 0, 0]),
                                                  np.array([-0.8, 0, 0, 0, 0, 0, 0]),
                                                  np.array([0, 0.4, 0, 0.6, 0, -0.3, 0]))]
        for guess in guesses:
            q = self._solve_from(np.asarray(p_W, dtype=float), guess)
            if q is not None:
                return q
        return None

    def _solve_from(self, p_W: np.ndarray, guess: np.ndarray) -> np.ndarray | None:
        plant = self._plant
        ik = InverseKinematics(plant, with_joint_limits=False)
        W = plant.world_frame()
        ik.AddPositionConstraint(self._frame, np.zeros(3), W, p_W - self._tol_p, p_W + self._tol_p)
        ik.AddOrientationConstraint(self._frame, RotationMatrix(), W, self._R_down, self._tol_R)
        q = ik.q()
        lower = plant.GetPositionLowerLimits() + self._margin
        upper = plant.GetPositionUpperLimits() - self._margin
        prog = ik.get_mutable_prog()
        prog.AddBoundingBoxConstraint(lower, upper, q)
        prog.AddQuadraticErrorCost(np.eye(len(guess)) * 0.1, NOMINAL_POSTURE, q)
        prog.SetInitialGuess(q, np.clip(guess, lower, upper))
        result = Solve(prog)
        if not result.is_success():
            return None
        q_sol = result.GetSolution(q)
        ctx = plant.CreateDefaultContext()
        plant.SetPositions(ctx, q_sol)
        X = self._frame.CalcPoseInWorld(ctx)
        if np.linalg.norm(X.translation() - p_W) > 10 * self._tol_p:
            return None
        return q_sol


def tool_pose(plant: MultibodyPlant, q: np.ndarray, tool_frame_name: str = TOOL_FRAME) -> RigidTransform:
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q)
    return plant.GetFrameByName(tool_frame_name).CalcPoseInWorld(ctx)
