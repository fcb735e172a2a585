"""A law is one tagged section of `controller:` (issue 35, item 3): the law-section form, the flat
form it replaces (which still loads into it), `--set` and `--controller` on both, and the errors
of a controller that is neither (no simulation)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drake_avic.config import ScenarioError, load_scenario, parse_scenario
from drake_avic.config.schema import FLAT_LAW_FIELDS
from drake_avic.core.laws.aic import AICParams
from drake_avic.core.laws.avic import AVICParams, FixedGMMParams
from drake_avic.core.laws.bac import BACParams
from drake_avic.core.laws.hybrid import ImpedanceParams
from drake_avic.core.laws.mrac import MRACLaw, MRACParams
from drake_avic.core.laws.registry import LAWS, LawSpec, law_kinds, law_spec, register
from drake_avic.io.resources import builtin_diagrams
from drake_avic.law_factory import make_control_law

SCENE = """\
name: law_scene
plan:
  start: [0.6, -0.3, 0.35]
  segments:
    - {to: [0.6, -0.3, 0.25], duration: 2.0}
"""


def parse(controller: str, overrides=()):
    return parse_scenario(SCENE + controller, "scene.yaml", overrides)


def error(controller: str, overrides=()) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        parse(controller, overrides)
    assert "\n" not in str(info.value)
    return info.value


def law_vars(law) -> dict:
    """A law's parameters and what follows from them, comparable with ==."""
    return {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in vars(law).items()
            if k not in ("MEMORY", "LEARNED", "_tick_model")}


# -- the law-section form ----------------------------------------------------------------


def test_the_law_is_the_key_of_its_section_with_its_defaults_beside_it():
    c = parse("controller:\n  stiffness_max: [1500, 1500, 1500, 150, 150, 150]\n  mrac: {omega: 2.0}\n").controller
    assert c.kind == "mrac" and c.laws == {"mrac": MRACParams(omega=2.0)}
    assert c.law == MRACParams(omega=2.0, zeta=1.0, kp_min_N_m=50.0) and not c.flat_form
    law = make_control_law(c)
    assert isinstance(law, MRACLaw) and law.kp_bounds == (50.0, 1500.0) and law.omega.tolist() == [2.0] * 3


@pytest.mark.parametrize("kind", ["impedance", "avic", "fixed_gmm", "mrac", "aic", "bac"])
def test_an_empty_or_null_section_is_the_law_with_its_defaults(kind):
    for text in (f"controller: {{{kind}: {{}}}}\n", f"controller:\n  {kind}:\n"):
        c = parse(text).controller
        assert c.kind == kind and c.law == law_spec(kind).params()


def test_no_controller_is_impedance_at_kmax():
    c = parse("").controller
    assert c.kind == "impedance" and c.law == ImpedanceParams(gains="max")


def test_each_default_is_its_params_dataclass_and_every_kind_is_registered():
    assert law_kinds()[:6] == ("impedance", "avic", "fixed_gmm", "mrac", "aic", "bac")
    assert (AVICParams().logistic_rate, AVICParams().error_midpoint_N, FixedGMMParams().components) == (4.0, 1.0, 5)
    assert (MRACParams().omega, MRACParams().zeta, MRACParams().kp_min_N_m) == (1.5, 1.0, 50.0)
    assert (AICParams().belief_rate, AICParams().action_rate, BACParams().kappa) == (5.0, 1000.0, 10.0)
    assert [(s.avic_host, s.mode_detection) for s in LAWS.values()][:6] == \
        [(False, False), (True, True), (True, True), (False, False), (False, False), (False, False)]


# -- the flat form -------------------------------------------------------------------------

FLAT_VALUES = {"impedance_gains": ("free", "free"), "logistic_rate": (5.5, 5.5), "error_midpoint_N": (0.7, 0.7),
               "damping_rule": ("paper", "paper"), "feedforward_direction": ("force", "force"),
               "igmm": ("{max_components: 6}", {"max_components": 6}), "fixed_gmm_components": (3, 3),
               "mrac_omega": (2.5, 2.5), "mrac_zeta": (0.8, 0.8), "aic_belief_rate": (7.0, 7.0),
               "aic_action_rate": (800.0, 800.0), "bac_kappa": (6.0, 6.0)}


def test_every_flat_law_field_is_tested():
    assert set(FLAT_VALUES) | {"fixed_gmm_log"} == set(FLAT_LAW_FIELDS)


@pytest.mark.parametrize("flat", sorted(FLAT_VALUES))
def test_a_flat_field_sets_the_same_value_as_its_section_in_every_law_it_belonged_to(flat):
    text, value = FLAT_VALUES[flat]
    kinds, name = FLAT_LAW_FIELDS[flat]
    old = parse(f"controller: {{kind: {kinds[0]}, {flat}: {text}}}\n").controller
    assert old.kind == kinds[0] and old.flat_form and set(old.laws) == set(kinds)
    for kind in kinds:
        new = parse(f"controller: {{{kind}: {{{name}: {text}}}}}\n").controller
        assert old.law_params(kind) == new.law
        got = getattr(new.law, name)
        assert (dataclasses.asdict(got) if dataclasses.is_dataclass(got) else got) == \
            ({**dataclasses.asdict(law_spec(kind).params().igmm), **value} if flat == "igmm" else value)
        assert law_vars(make_control_law(old, kind)) == law_vars(make_control_law(new))


def test_the_flat_form_keeps_every_laws_fields_for_another_kind():
    """`kind: avic` with `mrac_omega: 2`: --controller mrac takes ω = 2, as the flat bag did."""
    c = parse("controller: {kind: avic, mrac_omega: 2, logistic_rate: 3}\n").controller
    assert list(c.laws) == ["avic", "mrac", "fixed_gmm"]
    assert make_control_law(c, "mrac").omega.tolist() == [2.0] * 3
    assert make_control_law(c, "fixed_gmm").logistic_rate == 3.0
    assert make_control_law(c, "aic").belief_rate == AICParams.belief_rate      # none given: the defaults


def test_every_builtin_diagram_loads_into_the_law_section_form():
    for name, path in builtin_diagrams().items():
        c = load_scenario(path).controller
        assert c.flat_form and c.kind in ("avic", "impedance") and c.kind in c.laws, name
    spring = load_scenario(builtin_diagrams()["multi_spring"]).controller
    assert spring.law == AVICParams(feedforward_direction="force")
    assert spring.law_params("fixed_gmm") == FixedGMMParams(feedforward_direction="force")


def test_the_flat_forms_errors_name_its_fields():
    assert error("controller: {kind: mrac, mrac_omega: 0}\n").field == "controller.mrac_omega"
    assert error("controller: {kind: avic, igmm: {novelty_p: 1.0}}\n").field == "controller.igmm.novelty_p"
    assert error("controller: {kind: avic, fixed_gmm_log: /no/such.npz}\n").field == "controller.fixed_gmm_log"
    assert error("controller: {kind: avic, damping_rule: wild}\n").message.startswith("unknown damping rule 'wild'")
    err = error("controller: {kind: nonsense}\n")
    assert err.field == "controller.kind" and "nonsense" in err.message and "mrac" in err.message


def test_the_sections_errors_name_its_fields():
    assert error("controller: {mrac: {omega: 0}}\n").field == "controller.mrac.omega"
    assert error("controller: {avic: {igmm: {novelty_p: 1.0}}}\n").field == "controller.avic.igmm.novelty_p"
    assert error("controller: {fixed_gmm: {log: /no/such.npz}}\n").field == "controller.fixed_gmm.log"
    assert error("controller: {bac: {kappa: .nan}}\n").field == "controller.bac.kappa"
    err = error("controller: {mrac: {omga: 2}}\n")
    assert err.field == "controller.mrac.omga" and "did you mean 'omega'" in err.message
    err = error("controller: {mrak: {omega: 2}}\n")
    assert err.field == "controller.mrak" and "did you mean 'mrac'" in err.message and "bac" in err.message


# -- neither form: one line that shows the law-section form ---------------------------------


def test_two_laws_are_an_error_that_shows_one_section():
    err = error("controller: {avic: {}, mrac: {omega: 2}}\n")
    assert err.field == "controller" and "2 laws (avic, mrac)" in err.message
    assert "controller: {avic: {...}}" in err.message


def test_a_section_beside_the_flat_form_is_an_error_that_shows_the_section():
    err = error("controller: {kind: avic, logistic_rate: 5, mrac: {omega: 2}}\n")
    assert str(err).startswith("scene.yaml: controller: mixes the law section 'mrac' with the flat form's kind, "
                               "logistic_rate")
    err = error("controller: {logistic_rate: 5, avic: {}}\n")
    assert err.message.endswith("e.g. controller: {avic: {logistic_rate: 5}}")


# -- --set and --controller -------------------------------------------------------------------


def test_flat_overrides_keep_working_on_a_flat_file():
    s = load_scenario(builtin_diagrams()["porridge"], ["controller.kind=mrac", "controller.mrac_omega=2"])
    assert s.controller.kind == "mrac" and s.controller.law == MRACParams(omega=2.0)
    s = load_scenario(builtin_diagrams()["wall_friction"], ["controller.impedance_gains=free"])
    assert s.controller.law == ImpedanceParams(gains="free")


def test_overrides_of_a_section():
    assert parse("controller: {avic: {}}\n", ["controller.avic.logistic_rate=5"]).controller.law.logistic_rate == 5
    assert parse("", ["controller.mrac.omega=3"]).controller.law == MRACParams(omega=3.0)
    # Another law's section replaces the file's law (a tagged union), whatever form the value takes.
    c = parse("controller: {avic: {logistic_rate: 5}}\n", ["controller.mrac={zeta: 0.5}"]).controller
    assert c.kind == "mrac" and list(c.laws) == ["mrac"] and c.law == MRACParams(zeta=0.5)


def test_a_flat_override_on_a_section_is_a_one_line_error_naming_it():
    err = error("controller: {avic: {}}\n", ["controller.kind=mrac"])
    assert err.source == "scene.yaml" and "mixes the law section 'avic' with the flat form's kind" in err.message
    assert err.message.endswith("(after --set controller.kind=mrac)")
    err = error("controller: {kind: avic}\n", ["controller.mrac.omega=2"])
    assert "mixes the law section 'mrac' with the flat form's kind" in err.message


def test_controller_kind_takes_the_kinds_section_if_given_else_its_defaults():
    c = parse("controller: {mrac: {omega: 2.0}}\n").controller
    assert make_control_law(c, "mrac").omega.tolist() == [2.0] * 3
    assert law_vars(make_control_law(c, "aic")) == law_vars(make_control_law(parse("controller: {aic: {}}\n")
                                                                             .controller))
    with pytest.raises(ValueError, match="unknown controller kind 'nope' \\(known: impedance, avic"):
        make_control_law(c, "nope")


def test_the_fixed_gmm_log_is_named_as_the_file_spells_it_when_it_cannot_be_fitted(tmp_path):
    log = tmp_path / "log.npz"
    np.savez(log, t=np.zeros(3))
    for text, field in ((f"controller: {{fixed_gmm: {{log: {log}}}}}\n", "controller.fixed_gmm.log"),
                        (f"controller: {{kind: avic, fixed_gmm_log: {log}}}\n", "controller.fixed_gmm_log")):
        with pytest.raises(ScenarioError) as info:
            make_control_law(parse(text).controller, "fixed_gmm", "scene.yaml")
        assert (info.value.field, info.value.source) == (field, "scene.yaml")
        assert "no 'tool_velocity' signal" in info.value.message


# -- the registry ---------------------------------------------------------------------------


def test_a_kind_is_registered_once_and_is_a_scenario_key():
    with pytest.raises(ValueError, match="registered already"):
        register(LawSpec("mrac", MRACParams, MRACLaw))
    with pytest.raises(ValueError, match="not an identifier"):
        register(LawSpec("two words", MRACParams, MRACLaw))
    assert list(LAWS)[:6] == ["impedance", "avic", "fixed_gmm", "mrac", "aic", "bac"]
