"""Finding, reading (bounded YAML), overriding and validating profiles: `load_profile` is the only way in."""

from __future__ import annotations

import copy
import re
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import yaml
from pydantic import BaseModel, ValidationError

from rlhab.errors import ProfileError, shown
from rlhab.profile.limits import DEFAULT_PROFILE, MAX_PROFILE_BYTES, MAX_YAML_DEPTH, MAX_YAML_NODES
from rlhab.profile.sections import Profile


def bundled_profiles() -> list[str]:
    """Names of the profiles shipped with rlhab."""
    return sorted(p.name for p in resources.files("rlhab").joinpath("profiles").iterdir() if p.name.endswith(".yaml"))


def _resolve(name_or_path: str | Path) -> tuple[str, str]:
    """(display name, YAML text): a bare name (no folder in it) is a bundled profile, or else a
    file of that name here; anything with a folder in it (``./six_agents.yaml``) is a file."""
    text_name = str(name_or_path)
    label = shown(text_name, quote=False)
    bare = "/" not in text_name and "\\" not in text_name and not text_name.startswith("~")
    if bare and text_name:
        for cand in [text_name] if text_name.endswith((".yaml", ".yml")) else [text_name + ".yaml"]:
            res = resources.files("rlhab").joinpath("profiles").joinpath(cand)
            if res.is_file():
                return cand, res.read_text(encoding="utf-8")
    path = Path(text_name).expanduser()
    if text_name and path.is_file():
        try:
            if path.stat().st_size > MAX_PROFILE_BYTES:
                raise ProfileError(f"profile {label}: larger than {MAX_PROFILE_BYTES:,} bytes, too large for a profile", param="profile")
            with open(path, encoding="utf-8") as fh:
                return text_name, fh.read(MAX_PROFILE_BYTES + 1)
        except (OSError, UnicodeDecodeError) as err:
            raise ProfileError(f"profile {label}: cannot be read ({getattr(err, 'strerror', None) or type(err).__name__})", param="profile") from None
    raise ProfileError(
        f"profile {label}: no such file and no bundled profile of that name "
        f"(bundled: {', '.join(bundled_profiles())}; a file in this folder: ./NAME.yaml)",
        param="profile",
    )


def _yaml_children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    return list(node.value) if isinstance(node, yaml.SequenceNode) else []


def _check_yaml_size(root: yaml.Node, source: str, param: str | None = None) -> None:
    """Refuse a document whose aliases expand past MAX_YAML_NODES values (a "billion laughs"),
    that nests deeper than MAX_YAML_DEPTH, or that refers to itself; before anything is built."""
    size: dict[int, int] = {}
    open_nodes: set[int] = set()
    stack: list[tuple[yaml.Node, int, bool]] = [(root, 0, False)]
    while stack:
        node, depth, done = stack.pop()
        key = id(node)
        if done:
            open_nodes.discard(key)
            size[key] = 1 + sum(size[id(c)] for c in _yaml_children(node))
            if size[key] > MAX_YAML_NODES:
                raise ProfileError(f"{source}: expands to more than {MAX_YAML_NODES:,} values (through its aliases); not a profile", param=param)
        elif key in open_nodes:
            raise ProfileError(f"{source}: an alias refers to a value that contains it; not allowed", param=param)
        elif key not in size:
            if depth > MAX_YAML_DEPTH:
                raise ProfileError(f"{source}: nested deeper than {MAX_YAML_DEPTH} levels; not a profile", param=param)
            open_nodes.add(key)
            stack.append((node, depth, True))
            stack.extend((c, depth + 1, False) for c in _yaml_children(node))


def read_yaml(text: str, source: str, param: str | None = None) -> Any:
    """yaml.safe_load within bounds (size, alias expansion, nesting), for profiles and --set values;
    a bound crossed is a ProfileError naming `source` (and `param`, the argument that gave the
    text), malformed YAML is yaml.YAMLError."""
    if len(text) > MAX_PROFILE_BYTES:
        raise ProfileError(f"{source}: larger than {MAX_PROFILE_BYTES:,} characters, too large for a profile", param=param)
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_yaml_size(node, source, param)
        return loader.construct_document(node)
    except RecursionError:
        raise ProfileError(f"{source}: nested deeper than {MAX_YAML_DEPTH} levels; not a profile", param=param) from None
    finally:
        loader.dispose()


def parse_override(item: str) -> tuple[str, Any]:
    """'key.sub=value' -> ('key.sub', value), the value read as a YAML scalar or list."""
    if "=" not in item:
        raise ProfileError(f"override {shown(item, quote=False)}: expected key=value (e.g. episode.steps=100)", param="override")
    key, _, raw = item.partition("=")
    key = key.strip()
    try:
        value = read_yaml(raw, f"override {shown(key, quote=False)}", "override") if raw.strip() else ""
    except yaml.YAMLError:
        value = raw
    return key, value


def _apply_overrides(data: dict[str, Any], overrides: Mapping[str, Any], source: str) -> dict[str, Any]:
    data = copy.deepcopy(data)
    source = shown(source, quote=False)
    for dotted, value in overrides.items():
        parts = dotted.split(".")
        if not all(parts):
            raise ProfileError(f"profile {source}: override key {shown(dotted)} is empty or has an empty part (e.g. episode.steps)", param="profile")
        node = data
        for depth, part in enumerate(parts[:-1]):
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            if not isinstance(child, dict):
                where = ".".join(parts[: depth + 1])
                raise ProfileError(f"profile {source}: override {shown(dotted, quote=False)}: {shown(where, quote=False)} is not a section", param="profile")
            node = child
        node[parts[-1]] = value
    return data


def _schema_keys(keys: list[str]) -> list[str]:
    """`keys` up to the first that is not a field: the rest name a union's member types (pydantic's
    ``tuple[float, ...]``), which are no key of the user's."""
    model: Any = Profile
    out = []
    for k in keys:
        fields = getattr(model, "model_fields", None)
        if not fields or k not in fields:
            break
        out.append(k)
        model = fields[k].annotation
    return out


def _field(keys: list[str]):
    """(section model holding keys[-1], its FieldInfo or None), or (None, None) off the schema."""
    model: type[BaseModel] = Profile
    for k in keys[:-1]:
        info = model.model_fields.get(k)
        if info is None or not (isinstance(info.annotation, type) and issubclass(info.annotation, BaseModel)):
            return None, None
        model = info.annotation
    return model, model.model_fields.get(keys[-1]) if keys else None


# pydantic's Python type names -> what a YAML author writes (number and integer already are words)
_WORDS = {"tuple": "a list", "list": "a list", "string": "text", "dictionary": "a section (a mapping of keys)"}
_VALID = re.compile(r"^Input should be a valid (\w+)\b")


def _words(msg: str) -> str:
    """'Input should be a valid tuple' -> 'must be a list': no Python type names in a refusal."""
    m = _VALID.match(msg)
    return f"must be {_WORDS[m.group(1)]}" if m and m.group(1) in _WORDS else msg


def _describe(err: ValidationError, data: Mapping[str, Any], source: str) -> str:
    first = err.errors()[0]
    raw_keys = [str(p) for p in first["loc"] if not isinstance(p, int)]
    keys = raw_keys if first["type"] == "extra_forbidden" else _schema_keys(raw_keys)
    loc = shown(".".join(keys), quote=False)
    msg = first["msg"].removeprefix("Value error, ")
    source = shown(source, quote=False)
    if not keys or msg.startswith(f"{'.'.join(keys)}.") or msg.startswith(f"{'.'.join(keys)} "):
        return f"profile {source}: {msg}"  # a whole-profile or section check: its message names the keys itself
    section, info = _field(keys)
    if first["type"] == "extra_forbidden":
        allowed = [k for k in section.model_fields if k != "name"] if section else []
        where = shown(".".join(keys[:-1]), quote=False) or "the top level"
        hint = f"allowed in {where}: {', '.join(allowed)}" if allowed else "see rlhab/profile/sections.py for the allowed keys"
        return f"profile {source}: unknown key {loc} ({hint})"
    # the whole value the user wrote (pydantic reports only the bad item of a list)
    value: Any = data
    for k in keys:
        value = value.get(k) if isinstance(value, Mapping) else None
    if first["type"] == "missing":
        if value is None:
            return f"profile {source}: {loc} is required"
        msg = "too few items"
    if len(raw_keys) > len(keys):  # a union (e.g. region.no_fly: zones or a path): every member's words
        same = [e for e in err.errors() if _schema_keys([str(p) for p in e["loc"] if not isinstance(p, int)]) == keys]
        kinds = [k for k in dict.fromkeys(_words(e["msg"]) for e in same) if k.startswith("must be ")]
        msg = " or ".join(kinds[:1] + [k.removeprefix("must be ") for k in kinds[1:]]) if kinds else _words(msg)
    else:
        msg = _words(msg)
    if len(first["loc"]) > len(keys) and info is not None and info.description:
        msg += f" (expected {info.description})"
    return f"profile {source}: {loc} = {shown(value)} is not allowed: {msg}"


def profile_from_dict(data: Mapping[str, Any], source: str = "custom") -> Profile:
    """Validate a dict (as read from YAML) into a Profile, or raise ProfileError."""
    if not isinstance(data, Mapping):
        raise ProfileError(f"profile {shown(source, quote=False)}: expected a mapping of keys at the top level, got {type(data).__name__}", param="profile")
    data = dict(data)
    data.setdefault("name", source)
    try:
        return Profile.model_validate(data)
    except ValidationError as err:
        raise ProfileError(_describe(err, data, source), param="profile") from None


def load_profile(name_or_path: str | Path | Profile | None = None, overrides: Mapping[str, Any] | None = None) -> Profile:
    """Find, parse, override and validate a profile (None: `DEFAULT_PROFILE`)."""
    if name_or_path is None:
        name_or_path = DEFAULT_PROFILE
    if isinstance(name_or_path, Profile):
        if not overrides:
            return name_or_path
        return profile_from_dict(_apply_overrides(name_or_path.to_dict(), overrides, name_or_path.name), name_or_path.name)
    source, text = _resolve(name_or_path)
    label = f"profile {shown(source, quote=False)}"
    try:
        data = read_yaml(text, label, "profile")
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ProfileError(f"{label}: not valid YAML{where}", param="profile") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ProfileError(f"{label}: expected a mapping of keys at the top level, got {type(data).__name__}", param="profile")
    data.pop("name", None)
    if overrides:
        data = _apply_overrides(data, overrides, source)
    return profile_from_dict(data, source)
