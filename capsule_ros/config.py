"""Reading ROS 2 parameters files (``node: ros__parameters: ...``) without ROS.

The same YAML file feeds ``ros2 run ... --ros-args --params-file FILE`` and the
``capsule-ros`` command line.  Sections ``/**`` (all nodes) and the node's own
name are merged, the node's own section winning, and nested mappings are
flattened to dotted names exactly as rclpy does.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Iterable, Mapping

import yaml

from .model.params import PARAMETER_SPECS, CapsuleParams, ParameterError, show, unknown_names
from .paths import share_file
from .sim.contract import SIMULATOR_NODE

__all__ = ['default_config_path', 'load_parameters_file', 'load_capsule_params', 'parse_overrides']


def default_config_path() -> Path:
    """``config/default.yaml``: from the installed share directory, else the source tree."""
    installed = share_file('capsule_ros', 'config', 'default.yaml')
    if installed is not None:
        return installed
    candidate = Path(__file__).resolve().parent.parent / 'config' / 'default.yaml'
    if candidate.is_file():
        return candidate
    raise FileNotFoundError('config/default.yaml of capsule_ros not found (is the package installed?)')


def _flatten(prefix: str, tree: Mapping[str, Any], out: dict[str, Any]) -> None:
    for key, value in tree.items():
        name = f'{prefix}.{key}' if prefix else str(key)
        if isinstance(value, Mapping):
            _flatten(name, value, out)
        else:
            out[name] = value


def load_parameters_file(path: str | os.PathLike, node: str = SIMULATOR_NODE) -> dict[str, Any]:
    """Flat ``{dotted.name: value}`` of ``node`` in a ROS 2 parameters file."""
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text(encoding='utf-8'))
    except FileNotFoundError:
        raise ParameterError(f'parameters file {path} does not exist') from None
    except IsADirectoryError:
        raise ParameterError(f'parameters file {path} is a directory') from None
    except UnicodeDecodeError:
        raise ParameterError(f'parameters file {path} is not a text file (UTF-8)') from None
    except OSError as exc:
        raise ParameterError(f'cannot read parameters file {path}: {exc.strerror or exc}') from None
    except yaml.YAMLError as exc:
        raise ParameterError(f'parameters file {path} is not valid YAML: {_yaml_problem(exc)}') from None
    except RecursionError:   # the YAML composer recurses once per nesting level
        raise ParameterError(f'parameters file {path} is nested too deeply') from None
    if not isinstance(doc, Mapping):
        raise ParameterError(f'parameters file {path} must map node names to ros__parameters')
    flat: dict[str, Any] = {}
    found = False
    for section in ('/**', node, '/' + node):
        body = doc.get(section)
        if body is None:
            continue
        if not isinstance(body, Mapping) or not isinstance(body.get('ros__parameters'), Mapping):
            raise ParameterError(f'{path}: section {section!r} has no ros__parameters mapping')
        try:
            _flatten('', body['ros__parameters'], flat)
        except RecursionError:   # nested too deeply, or a YAML alias that contains itself
            raise ParameterError(f'{path}: section {section!r} is nested too deeply or refers to '
                                 'itself (a YAML alias inside its own anchor)') from None
        found = True
    if not found:
        raise ParameterError(f'{path}: no section "/**" or "{node}" with ros__parameters')
    return flat


def _yaml_problem(exc: yaml.YAMLError) -> str:
    """One line: what the YAML parser found wrong and where."""
    mark = getattr(exc, 'problem_mark', None)
    what = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
    return f'{what} (line {mark.line + 1}, column {mark.column + 1})' if mark else what


def parse_overrides(items: Iterable[str]) -> dict[str, Any]:
    """``NAME=VALUE`` strings (``--set``) to a dict; VALUE is read as YAML (numbers, lists)."""
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition('=')
        if not sep or not name:
            raise ParameterError(f'--set expects NAME=VALUE, got {show(item)}')
        try:
            out[name.strip()] = _number_text(yaml.safe_load(text))
        except yaml.YAMLError:
            raise ParameterError(f'--set {name}: cannot read value {show(text)}') from None
        except RecursionError:
            raise ParameterError(f'--set {name}: the value is nested too deeply or refers to '
                                 'itself') from None
    return out


def _number_text(value: Any) -> Any:
    """YAML 1.1 reads ``1e-308`` (no dot) as a string: a string that is a float literal is the
    number it spells (also inside lists); anything else is left as it is."""
    if isinstance(value, list):
        return [_number_text(v) for v in value]
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def load_capsule_params(path: str | os.PathLike | None = None,
                        overrides: Mapping[str, Any] | None = None,
                        node: str = SIMULATOR_NODE) -> CapsuleParams:
    """Model parameters from a parameters file (default ``config/default.yaml``) plus overrides.

    Every physical parameter must be in the file (a missing one is refused by
    name); overrides must name known parameters.
    """
    flat = load_parameters_file(path if path is not None else default_config_path(), node)
    if overrides:
        bad = unknown_names(overrides)
        if bad:
            known = ', '.join(s.name for s in PARAMETER_SPECS)
            named = ', '.join(show(b) for b in bad[:5]) + (f' (+{len(bad) - 5} more)' if len(bad) > 5 else '')
            raise ParameterError(f'unknown parameter(s) {named}; known: {known}, folds.*')
        flat.update(overrides)
    for name, value in flat.items():
        if isinstance(value, float) and not math.isfinite(value):
            raise ParameterError(f'{show(name)} must be finite, got {value!r}')
    return CapsuleParams.from_flat(flat, strict=True)
