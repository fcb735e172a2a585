"""Drake LeafSystems of the station (one per module)."""
from drake_avic.systems.avic_controller import AVICController
from drake_avic.systems.contact_anticipator import ContactAnticipator
from drake_avic.systems.force_field import ForceField
from drake_avic.systems.force_torque_receiver import ForceTorqueReceiver
from drake_avic.systems.force_torque_sender import ForceTorqueSender
from drake_avic.systems.task_plan_source import TaskPlanSource
from drake_avic.systems.mode_detector import ModeDetector
from drake_avic.systems.status_freeze import StatusFreeze
from drake_avic.systems.task_space_controller import TaskSpaceController
from drake_avic.systems.tool_wrench_estimator import ToolWrenchEstimator
from drake_avic.systems.torque_safety import TorqueSafety
from drake_avic.systems.trajectory_retimer import TrajectoryRetimer
from drake_avic.systems.wrench_sensor import WrenchSensor

__all__ = ["AVICController", "ContactAnticipator", "ForceField", "ForceTorqueReceiver", "ForceTorqueSender",
           "ModeDetector", "StatusFreeze", "TaskPlanSource", "TaskSpaceController", "ToolWrenchEstimator",
           "TorqueSafety", "TrajectoryRetimer", "WrenchSensor"]
