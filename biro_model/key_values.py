"""One reader for the ``KEY=VALUE,KEY=VALUE`` text of terrain specs, perturbations and reward
overrides: every caller gets the same syntax and the same errors (the item, the key, the keys
allowed, the value that did not read)."""

from __future__ import annotations

from collections.abc import Callable, Collection
from typing import Any

from biro_model.errors import ConfigError


def parse_key_values(
    text: str,
    what: str,
    keys: Collection[str],
    convert: Callable[[str, str], Any],
    expected: str | Callable[[str], str] = "a number",
) -> dict[str, Any]:
    """``"a=1, b=2"`` -> {"a": convert("a", "1"), "b": ...}; empty items are skipped, a later key
    wins. ``what`` names the text in errors (``terrain spec 'slope:...'``, ``--reward-scales``);
    ``convert`` raises ValueError for a value it cannot read, reported as expected ``expected``
    (a callable ``expected(key)`` names it per key)."""
    values: dict[str, Any] = {}
    allowed = ", ".join(sorted(keys))
    for item in filter(None, (part.strip() for part in text.split(","))):
        key, eq, raw = item.partition("=")
        key, raw = key.strip(), raw.strip()
        if not eq:
            raise ConfigError(f"{what}: expected KEY=VALUE, found {item!r} (keys: {allowed})")
        if key not in keys:
            raise ConfigError(f"{what}: unknown key {key!r} (keys: {allowed})")
        try:
            values[key] = convert(key, raw)
        except ValueError as error:
            kind = expected(key) if callable(expected) else expected
            raise ConfigError(f"{what}: key {key!r} expected {kind}, found {raw!r}") from error
    return values
