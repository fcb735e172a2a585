"""Loading a scenario: YAML through ``pydrake.common.yaml.yaml_load_typed``, after a walk of the
raw YAML against the schema that names the exact field of any problem (``plan.segments[2].duration``),
duplicate keys, and the ``--set FIELD=VALUE`` override language."""
from __future__ import annotations

import dataclasses
import difflib
import re
import types
import typing
from pathlib import Path
from typing import Any, Optional, Sequence, Union

import yaml
from pydrake.common.yaml import yaml_dump, yaml_load, yaml_load_typed

from drake_avic.config.errors import ScenarioError, join_path as _join
from drake_avic.config.schema import FLAT_LAW_FIELDS, Controller, Scenario, resolve_field_types
from drake_avic.config.validation import validate
from drake_avic.core.laws.registry import law_kinds, law_spec

__all__ = ["apply_override", "load_scenario", "parse_scenario"]


# --------------------------------------------------------------------------
# Raw (untyped) schema check
# --------------------------------------------------------------------------

def _optional_inner(tp: Any) -> Optional[Any]:
    """X for Optional[X] (or X | None), else None."""
    if typing.get_origin(tp) in (Union, types.UnionType):
        args = typing.get_args(tp)
        if len(args) == 2 and type(None) in args:
            return args[0] if args[1] is type(None) else args[1]
    return None


def _list_inner(tp: Any) -> Optional[Any]:
    if typing.get_origin(tp) in (list, typing.List):
        (inner,) = typing.get_args(tp)
        return inner
    return None


def _describe(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _field_hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _unknown_field_message(key: Any, known: Sequence[str], also: Sequence[str] = ()) -> str:
    """`also`: names accepted but not listed (the controller's flat form), for the did-you-mean."""
    message = f"unknown field '{key}' (known: {', '.join(known)})"
    close = difflib.get_close_matches(str(key), [*known, *also], n=1)
    if close:
        message += f"; did you mean '{close[0]}'?"
    return message


# --------------------------------------------------------------------------
# The controller: shared fields and one law section (or the flat form)
# --------------------------------------------------------------------------

def _flat_field_type(name: str) -> Any:
    """The type of a flat-form law field: its field's in the (first) law it sets."""
    kinds, field_name = FLAT_LAW_FIELDS[name]
    return _field_hints(law_spec(kinds[0]).params)[field_name]


def _keys(tp: type) -> dict[str, Any]:
    """The keys a mapping of dataclass `tp` may have, and their types: its fields (those the file
    gives); for the controller also one section per law kind and the flat form's law fields."""
    hints = _field_hints(tp)
    keys = {f.name: hints[f.name] for f in dataclasses.fields(tp) if not f.metadata.get("loaded")}
    if tp is Controller:
        if clash := set(keys).union(FLAT_LAW_FIELDS).intersection(law_kinds()):
            raise TypeError(f"a law's kind is a controller field: {sorted(clash)}")  # a registry line's mistake
        keys.update({kind: law_spec(kind).params for kind in law_kinds()})
        keys.update({name: _flat_field_type(name) for name in FLAT_LAW_FIELDS})
    return keys


def _listed(tp: type) -> list[str]:
    """The keys an unknown-field message lists (not the controller's flat form)."""
    return [k for k in _keys(tp) if not (tp is Controller and (k in FLAT_LAW_FIELDS or k == "kind"))]


def _new_form_example(kind: str, flat: dict) -> str:
    """`controller: {kind: {...}}` with the flat fields of `kind` given in `flat`."""
    inside = {FLAT_LAW_FIELDS[k][1]: v for k, v in flat.items() if kind in FLAT_LAW_FIELDS[k][0]}
    text = yaml.safe_dump(inside, default_flow_style=True, sort_keys=False, width=10**6).strip() if inside else "{...}"
    return f"controller: {{{kind}: {text}}}"


def _controller_form(out: dict, sections: dict, flat: dict, path: str, source: str) -> dict:
    """The checked controller mapping in one form: the shared fields, `kind`, `laws` (the law
    sections by kind) and `flat_form`. Two law sections, or a section beside the flat form's
    `kind` or law fields, are an error that shows the law-section form."""
    if len(sections) > 1:
        names = list(sections)
        raise ScenarioError(source, path, f"gives {len(names)} laws ({', '.join(names)}): a controller has "
                                          f"one law section, e.g. controller: {{{names[0]}: {{...}}}}")
    old = [k for k in ("kind", *flat) if k in out or k in flat]
    if sections:
        (kind, section), = sections.items()
        if old:
            raise ScenarioError(source, path, f"mixes the law section '{kind}' with the flat form's "
                                              f"{', '.join(old)}: give one law section with its parameters "
                                              f"in it, e.g. {_new_form_example(kind, flat)}")
        return {**out, "kind": kind, "laws": {kind: section}}
    kind = out.get("kind", Controller.kind)
    if kind not in law_kinds():
        raise ScenarioError(source, _join(path, "kind"),
                            f"unknown controller kind '{kind}' (known: {', '.join(law_kinds())})")
    laws: dict[str, dict] = {kind: {}}
    for name, value in flat.items():
        kinds, field_name = FLAT_LAW_FIELDS[name]
        for k in kinds:
            laws.setdefault(k, {})[field_name] = value
    return {**out, "kind": kind, "laws": laws, "flat_form": bool(old)}


def _check_controller_raw(value: dict, path: str, source: str) -> dict:
    """`_check_raw` of the controller mapping (already known to be one)."""
    keys = _keys(Controller)
    kinds = set(law_kinds())
    out: dict[str, Any] = {}
    sections: dict[str, dict] = {}
    flat: dict[str, Any] = {}
    for key, sub in value.items():
        sub_path = _join(path, str(key))
        if key not in keys:
            raise ScenarioError(source, sub_path, _unknown_field_message(
                key, _listed(Controller), [*FLAT_LAW_FIELDS, "kind"]))
        if key in kinds:         # `mrac:` (null) is that law with its defaults
            sections[key] = {} if sub is None else _check_raw(sub, keys[key], sub_path, source)
            continue
        if sub is None and (dataclasses.is_dataclass(keys[key]) or _list_inner(keys[key]) is not None):
            continue  # an empty section (`igmm:`) means "use the defaults"
        (flat if key in FLAT_LAW_FIELDS else out)[key] = _check_raw(sub, keys[key], sub_path, source)
    return _controller_form(out, sections, flat, path, source)


def _check_raw(value: Any, tp: Any, path: str, source: str) -> Any:
    """Checks raw YAML data against the schema type; returns it normalised
    (number strings such as ``5.0e6`` converted, nulls for sections dropped)."""
    inner = _optional_inner(tp)
    if inner is not None:
        if value is None:
            return None
        return _check_raw(value, inner, path, source)

    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ScenarioError(source, path or "<root>", f"expected a mapping, got {_describe(value)}")
        if "_tag" in value:
            raise ScenarioError(source, path or "<root>", f"unexpected YAML tag {value['_tag']}")
        if tp is Controller:
            return _check_controller_raw(value, path, source)
        fields = {f.name: f for f in dataclasses.fields(tp)}
        hints = _keys(tp)
        out: dict[str, Any] = {}
        for key, sub in value.items():
            sub_path = _join(path, str(key))
            if key not in hints:
                raise ScenarioError(source, sub_path, _unknown_field_message(key, list(hints)))
            sub_tp = hints[key]
            if sub is None and _optional_inner(sub_tp) is None and (
                dataclasses.is_dataclass(sub_tp) or _list_inner(sub_tp) is not None
            ):
                continue  # an empty section (`robot:`) means "use the defaults"
            out[key] = _check_raw(sub, sub_tp, sub_path, source)
        for name, f in fields.items():
            if f.metadata.get("required") and name not in out:
                raise ScenarioError(source, _join(path, name), "missing required field")
        return out

    element = _list_inner(tp)
    if element is not None:
        if not isinstance(value, list):
            raise ScenarioError(source, path, f"expected a list, got {_describe(value)}")
        return [_check_raw(v, element, f"{path}[{i}]", source) for i, v in enumerate(value)]

    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float, str)):
            raise ScenarioError(source, path, f"expected a number, got {_describe(value)}")
        if isinstance(value, str):
            try:
                return float(value)
            except ValueError:
                raise ScenarioError(source, path, f"expected a number, got {_describe(value)}") from None
        return value

    if tp is int:
        if isinstance(value, bool) or not isinstance(value, (int, float, str)):
            raise ScenarioError(source, path, f"expected an integer, got {_describe(value)}")
        if isinstance(value, float):
            if value.is_integer():
                return int(value)
            raise ScenarioError(source, path, f"expected an integer, got {_describe(value)}")
        if isinstance(value, str):
            try:
                return int(value)
            except ValueError:
                raise ScenarioError(source, path, f"expected an integer, got {_describe(value)}") from None
        return value

    if tp is str:
        if not isinstance(value, str):
            raise ScenarioError(source, path, f"expected a string, got {_describe(value)}")
        return value

    if tp is bool:
        if not isinstance(value, bool):
            raise ScenarioError(source, path, f"expected true or false, got {_describe(value)}")
        return value

    raise TypeError(f"unsupported schema type {tp!r} at {path}")  # programming error


# --------------------------------------------------------------------------
# Overrides
# --------------------------------------------------------------------------

_NAME = r"[A-Za-z_][A-Za-z0-9_]*"
_PATH_RE = re.compile(rf"^{_NAME}(\[\d+\])*(\.{_NAME}(\[\d+\])*)*$")
_TOKEN_RE = re.compile(rf"({_NAME})|\[(\d+)\]")


def _path_tokens(path: str) -> list[Union[str, int]]:
    tokens: list[Union[str, int]] = []
    for m in _TOKEN_RE.finditer(path):
        tokens.append(m.group(1) if m.group(1) is not None else int(m.group(2)))
    return tokens


def _field_default(cls: type, name: str) -> Any:
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return f.default


def _parse_override_value(text: str, leaf_tp: Any, path: str) -> Any:
    try:
        value = yaml_load(data="v: " + text)["v"]
        node = yaml.compose("v: " + text, Loader=yaml.SafeLoader).value[0][1]
        _reject_duplicate_keys(node, path, "--set", set())
    except yaml.YAMLError as e:
        problem = getattr(e, "problem", None) or str(e)
        raise ScenarioError("--set", path, f"cannot parse value {text!r}: {problem}") from None
    # `--set name=1` or `--set controller.kind=no`: a string field takes the text.
    if leaf_tp is str and isinstance(value, (bool, int, float)) and text.strip():
        return text.strip()
    return value


def apply_override(raw: dict, assignment: str) -> None:
    """Applies one ``FIELD=VALUE`` assignment (VALUE parsed as YAML) to the
    raw scenario mapping ``raw``, in place.  Missing sections are created."""
    source = "--set"
    if "=" not in assignment:
        raise ScenarioError(source, assignment.strip() or "<empty>", "expected FIELD=VALUE")
    path, text = assignment.split("=", 1)
    path = path.strip()
    if not _PATH_RE.match(path):
        raise ScenarioError(source, path or "<empty>", "not a field path (e.g. surfaces[1].friction)")
    if not isinstance(raw, dict):
        raise ScenarioError(source, path, "the scenario is not a mapping")
    tokens = _path_tokens(path)

    container: Any = raw
    tp: Any = Scenario
    walked = ""
    for pos, token in enumerate(tokens):
        last = pos == len(tokens) - 1
        inner = _optional_inner(tp)
        if inner is not None:
            tp = inner
        if isinstance(token, str):
            if not dataclasses.is_dataclass(tp):
                kind = "a list" if _list_inner(tp) is not None else "not a section"
                raise ScenarioError(source, path, f"'{walked}' is {kind}; it has no field '{token}'")
            if not isinstance(container, dict):
                raise ScenarioError(source, path, f"'{walked}' is {_describe(container)} in the file, not a mapping")
            keys = _keys(tp)
            if token not in keys:
                raise ScenarioError(source, path, _unknown_field_message(
                    token, _listed(tp), [*FLAT_LAW_FIELDS, "kind"] if tp is Controller else ()))
            sub_tp = keys[token]
            if tp is Controller and token in law_kinds():
                # The law is a tagged union: setting one law's section replaces the file's law.
                for other in [k for k in container if k in law_kinds() and k != token]:
                    del container[other]
            walked = _join(walked, token)
            if last:
                container[token] = _parse_override_value(text, sub_tp, path)
                return
            if container.get(token) is None:
                # Absent (or null) section: create it so the walk can go on.
                target_tp = _optional_inner(sub_tp) or sub_tp
                if dataclasses.is_dataclass(target_tp):
                    container[token] = {}
                elif _list_inner(target_tp) is not None:
                    default = _field_default(tp, token)
                    container[token] = list(default) if isinstance(default, list) else []
                else:
                    raise ScenarioError(source, path, f"'{walked}' is not a section")
            container = container[token]
            tp = sub_tp
        else:
            element = _list_inner(tp)
            if element is None:
                raise ScenarioError(source, path, f"'{walked}' is not a list")
            if not isinstance(container, list):
                raise ScenarioError(source, path, f"'{walked}' is {_describe(container)} in the file, not a list")
            if token >= len(container):
                raise ScenarioError(
                    source, path, f"index {token} out of range ({walked} has {len(container)} entries)"
                )
            walked = f"{walked}[{token}]"
            if last:
                container[token] = _parse_override_value(text, element, path)
                return
            if container[token] is None and dataclasses.is_dataclass(_optional_inner(element) or element):
                container[token] = {}
            container = container[token]
            tp = element


# --------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------


def _reject_duplicate_keys(node: Any, path: str, source: str, seen_nodes: set) -> None:
    """Raise ScenarioError at the first mapping key given twice (YAML would keep the last)."""
    if id(node) in seen_nodes:
        return
    seen_nodes.add(id(node))
    if isinstance(node, yaml.MappingNode):
        lines: dict[str, int] = {}
        for key, value in node.value:
            name = key.value if isinstance(key, yaml.ScalarNode) else None
            sub_path = _join(path, str(name))
            line = key.start_mark.line + 1
            if name in lines:
                raise ScenarioError(source, sub_path, f"duplicate key '{name}' at line {line} "
                                                      f"(first given at line {lines[name]})")
            if name is not None:
                lines[name] = line
            _reject_duplicate_keys(value, sub_path, source, seen_nodes)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _reject_duplicate_keys(item, f"{path}[{i}]", source, seen_nodes)


def _load_raw(text: str, source: str) -> dict:
    if not text.strip():
        raise ScenarioError(source, "<root>", "empty scenario (expected a mapping with 'name' and 'plan')")
    try:
        raw = yaml_load(data=text)
        _reject_duplicate_keys(yaml.compose(text, Loader=yaml.SafeLoader), "", source, set())
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e)
        raise ScenarioError(source, "<yaml>", f"syntax error at {where}{problem}") from None
    if raw is None:
        raise ScenarioError(source, "<root>", "empty scenario (expected a mapping with 'name' and 'plan')")
    if not isinstance(raw, dict):
        raise ScenarioError(source, "<root>", f"expected a mapping at the top level, got {_describe(raw)}")
    return raw


def _blame(field_path: str, overridden: Sequence[str]) -> bool:
    """True if an error at field_path is at or under an overridden path."""
    return any(
        field_path == p or field_path.startswith(p + ".") or field_path.startswith(p + "[")
        for p in overridden
    )


def parse_scenario(text: str, source: str = "<string>", overrides: Sequence[str] = ()) -> Scenario:
    """Parses scenario YAML text, applies ``--set`` overrides, validates."""
    if isinstance(overrides, str):
        overrides = (overrides,)
    raw = _load_raw(text, source)
    overridden: list[str] = []
    for assignment in overrides:
        apply_override(raw, assignment)
        overridden.append(assignment.split("=", 1)[0].strip())
    try:
        normalised = _check_raw(raw, Scenario, "", source)
        laws = normalised.get("controller", {}).pop("laws", {})
        try:
            scenario = yaml_load_typed(schema=Scenario, data=yaml_dump(normalised))
            scenario.controller.laws = {kind: _load_law(kind, section) for kind, section in laws.items()}
        except Exception as e:  # should not happen after _check_raw
            raise ScenarioError(source, "<root>", f"cannot load: {e}") from None
        validate(scenario, source)
    except ScenarioError as e:
        if overridden and _blame(e.field, overridden):
            raise ScenarioError("--set", e.field, e.message) from None
        if overrides:
            applied = ", ".join(overrides)
            raise ScenarioError(e.source, e.field, f"{e.message} (after --set {applied})") from None
        raise
    return scenario


def _load_law(kind: str, section: dict) -> Any:
    """A law's section (checked by `_check_raw`) as its registered params dataclass."""
    params = law_spec(kind).params
    resolve_field_types(params)
    return yaml_load_typed(schema=params, data=yaml_dump(section))


def load_scenario(path: Union[str, Path], overrides: Sequence[str] = ()) -> Scenario:
    """Reads a scenario YAML file, applies ``--set`` overrides, validates."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(source, "<file>", "no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(source, "<file>", f"cannot read: {e}") from None
    return parse_scenario(text, source=source, overrides=overrides)

