"""The control laws by kind: adding a law is its module and one `register` line (docs/controllers.md,
"Adding a law").

A law's module holds its params dataclass (its `controller.<kind>:` section, each default once)
and its law class, a `HybridForceImpedanceLaw` whose classmethod `from_params(params, gains)`
builds it from that section and the `SharedGains` every law has (Kfree, Kmax, the force gains).
A params dataclass may check its own values with `check(check)` (a `hybrid.ParamsCheck`). The scenario's
schema, its validation, the law factory, the controller stack and `drake-avic list` all read this
registry; nothing else names the kinds.
"""
from __future__ import annotations

from dataclasses import dataclass

from drake_avic.core.laws.aic import AICLaw, AICParams
from drake_avic.core.laws.avic import AVICLaw, AVICParams, FixedGMMLaw, FixedGMMParams
from drake_avic.core.laws.bac import BACLaw, BACParams
from drake_avic.core.laws.hybrid import HybridForceImpedanceLaw, ImpedanceParams, ParamsCheck
from drake_avic.core.laws.mrac import MRACLaw, MRACParams

__all__ = ["LAWS", "LawSpec", "ParamsCheck", "law_kinds", "law_spec", "register"]


@dataclass(frozen=True)
class LawSpec:
    """One registry line: a kind, its params dataclass, its law class and what its host offers it."""

    kind: str
    params: type                  # the section's dataclass; `params()` is every default
    law: type                     # a HybridForceImpedanceLaw with `from_params(params, gains)`
    avic_host: bool = False       # hosted by systems.AVICController (mode inputs, forward models)
    mode_detection: bool = False  # the ModeDetector feeds it (`mode_detection.enabled`)


#: The registered laws by kind, in the order `drake-avic list` shows them.
LAWS: dict[str, LawSpec] = {}


def register(spec: LawSpec) -> LawSpec:
    """Add a law (its kind must be new); returns `spec`."""
    if spec.kind in LAWS:
        raise ValueError(f"a law of kind {spec.kind!r} is registered already ({LAWS[spec.kind].law.__name__})")
    if not spec.kind.isidentifier():
        raise ValueError(f"a law's kind is a scenario key: {spec.kind!r} is not an identifier")
    LAWS[spec.kind] = spec
    return spec


def law_kinds() -> tuple[str, ...]:
    """The registered kinds."""
    return tuple(LAWS)


def law_spec(kind: str) -> LawSpec:
    """The registry line of `kind`; ValueError naming the known kinds if there is none."""
    try:
        return LAWS[kind]
    except KeyError:
        raise ValueError(f"unknown controller kind {kind!r} (known: {', '.join(LAWS)})") from None


register(LawSpec("impedance", ImpedanceParams, HybridForceImpedanceLaw))
register(LawSpec("avic", AVICParams, AVICLaw, avic_host=True, mode_detection=True))
register(LawSpec("fixed_gmm", FixedGMMParams, FixedGMMLaw, avic_host=True, mode_detection=True))
register(LawSpec("mrac", MRACParams, MRACLaw))
register(LawSpec("aic", AICParams, AICLaw))
register(LawSpec("bac", BACParams, BACLaw))
