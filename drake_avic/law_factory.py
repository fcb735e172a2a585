"""The control law of a scenario's `controller:` section (numpy laws, `core.laws.registry`).

Every controller kind is one law hosted by `systems.TaskSpaceController`, which owns the shared
machinery (kinematics, dynamics compensation H, the wrench-to-torque map, limits).
`make_control_law` builds the law of the section's kind, or of another kind (`--controller`),
from that kind's section (its defaults when the scenario gives none) and the shared gains. What a
law's section names on disk (the fixed GMM's training log) is read here: core does no I/O.
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

from drake_avic.core.laws.avic import FixedGMMParams
from drake_avic.core.laws.hybrid import HybridForceImpedanceLaw, LawOutput, TaskSpaceState, critical_damping
from drake_avic.core.laws.registry import law_spec

if TYPE_CHECKING:
    from drake_avic.core.estimators.forward_model import FixedForwardModel
    from drake_avic.config import Controller


def make_control_law(controller: Controller, kind: str | None = None,
                     source: str = "<scenario>") -> HybridForceImpedanceLaw:
    """The law of `kind` (default `controller.kind`), built by its registered class from its
    section in `controller` (or its defaults) and the shared gains; ValueError for an unknown
    kind, ScenarioError (of file `source`) for a file its section names that cannot be used."""
    kind = kind or controller.kind
    spec = law_spec(kind)
    params = controller.law_params(kind)
    reader = _FILES.get(kind)
    return spec.law.from_params(params, controller, **(reader(params, controller, source) if reader else {}))


def _fixed_gmm_model(params: FixedGMMParams, controller: Controller, source: str) -> dict[str, Any]:
    """`fixed_model`: the model fitted on `params.log` (none without a log)."""
    if not params.log:
        return {"fixed_model": None}
    return {"fixed_model": fit_fixed_model(params.log, params.components, source,
                                           field=controller.field_path("fixed_gmm", "log"))}


#: What a law's section names on disk, read for `from_params`: kind -> (params, controller, source)
#: -> its extra keyword arguments.
_FILES: dict[str, Callable[..., dict[str, Any]]] = {"fixed_gmm": _fixed_gmm_model}


def fit_fixed_model(log_path: str | Path, n_components: int = FixedGMMParams.components,
                    source: str = "<scenario>", field: str = "controller.fixed_gmm.log") -> FixedForwardModel:
    """The fixed_gmm baseline's model: batch EM on the [S_{t−1}, D_t] rows of a trial's log.

    A log that cannot be read or fitted raises ScenarioError at `field`.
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
    raise ScenarioError(source, field, f"cannot fit the fixed GMM on {log_path} (expected a trial's log.npz): {cause}")


__all__ = ["HybridForceImpedanceLaw", "LawOutput", "TaskSpaceState", "critical_damping", "fit_fixed_model",
           "law_spec", "make_control_law"]
