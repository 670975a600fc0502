"""Output kinds by name: ``[[output]] kind = "vmc"`` -> the module ``wiimocapd.outputs.vmc``.

A kind is registered when its module is imported (:func:`register_output`); a kind not yet
registered is looked for as the module of that name in this package, so neither the config
nor the daemon imports an output it does not use (config.py imports none).
"""

from __future__ import annotations

import importlib
import importlib.util
import pkgutil
import re
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

from ..errors import ConfigError
from .base import Output, OutputEnv

#: A problem in an output's table: ``(key inside the table, message)``.
Problem = Callable[[str, str], None]
_C = TypeVar("_C", bound=type)
_KINDS: dict[str, Any] = {}
"""kind -> output class (typed loosely: the classes share a protocol, not a base)."""
_KIND_RE = re.compile(r"[a-z][a-z0-9_]{0,31}")
#: Modules of this package that are not outputs.
_NOT_OUTPUTS = frozenset({"base", "registry", "fanout"})


def register_output(kind: str) -> Callable[[_C], _C]:
    """Class decorator: ``kind`` is built by this class.

    The class has ``parse_settings(table, problem, where) -> settings`` (a classmethod or
    staticmethod: validate the config table, its ``kind`` key taken out, calling
    ``problem(key, message)`` for each bad key inside it, ``where`` being the table's own key
    such as ``output[1]``; return a frozen, comparable settings value, defaults where a key
    was bad) and is built as ``cls(settings, env)``.
    """
    if not _KIND_RE.fullmatch(kind):
        raise ValueError(f"output kind {kind!r}: expected a lower-case identifier")

    def register(cls: _C) -> _C:
        if kind in _KINDS and _KINDS[kind] is not cls:
            raise ValueError(f"output kind {kind!r} is registered twice")
        setattr(cls, "kind", kind)  # noqa: B010 - the Output protocol's class attribute
        _KINDS[kind] = cls
        return cls

    return register


def output_kinds() -> list[str]:
    """Every kind this installation can build (registered or a module of this package)."""
    from .. import outputs

    found = {m.name for m in pkgutil.iter_modules(outputs.__path__)
             if m.name not in _NOT_OUTPUTS and not m.name.startswith("_")}
    return sorted(found | set(_KINDS))


def output_class(kind: Any) -> Any:
    """The class registered for ``kind``, importing its module if needed; ConfigError naming
    the known kinds otherwise."""
    if isinstance(kind, str) and kind not in _KINDS and _KIND_RE.fullmatch(kind) \
            and kind not in _NOT_OUTPUTS:
        name = f"{__package__}.{kind}"
        if importlib.util.find_spec(name) is not None:
            importlib.import_module(name)
    cls = _KINDS.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise ConfigError(f"unknown output kind {kind!r} (known: {', '.join(output_kinds())})")
    return cls


def parse_settings(kind: str, table: Mapping[str, Any], problem: Problem, where: str) -> Any:
    """``kind``'s settings from its config table at ``where`` (ConfigError for an unknown
    kind)."""
    return output_class(kind).parse_settings(table, problem, where)


def make_output(kind: str, settings: Any, env: OutputEnv | None = None) -> Output:
    """A new, not yet opened output of ``kind``."""
    output: Output = output_class(kind)(settings, env or OutputEnv())
    return output
