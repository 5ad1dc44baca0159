"""HTML for the leaderboard site, built from escaped pieces.

:data:`Html` marks text that is already markup; every string that comes from the store enters a page
through :func:`esc` (or as an attribute value of :func:`tag`, which escapes it), so a name or a config
value can never open a tag. JSON handed to the page's scripts goes through :func:`json_script`, which
keeps ``</script>`` and friends out of the data.
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Iterable, Mapping
from typing import Any, NewType

Html = NewType("Html", str)
Attributes = Mapping[str, str | None]


def esc(value: object) -> Html:
    return Html(html.escape(str(value), quote=True))


def join(parts: Iterable[Html], separator: str = "") -> Html:
    return Html(separator.join(parts))


def tag(name: str, *children: Html, attributes: Attributes | None = None) -> Html:
    """``<name attributes>children</name>``; attributes whose value is None are left out."""
    attrs = "".join(f' {key}="{esc(value)}"' for key, value in (attributes or {}).items() if value is not None)
    return Html(f"<{name}{attrs}>{''.join(children)}</{name}>")


def text(name: str, value: object, attributes: Attributes | None = None) -> Html:
    """An element holding ``value`` as text."""
    return tag(name, esc(value), attributes=attributes)


def link(href: str, label: object) -> Html:
    return tag("a", esc(label), attributes={"href": href})


def table(header: Iterable[object], rows: Iterable[Iterable[Html]], attributes: Attributes | None = None) -> Html:
    """A table whose body rows are ready-made cells (``<td>`` or ``<th>`` elements)."""
    head = tag("thead", tag("tr", *(text("th", h) for h in header)))
    body = tag("tbody", *(tag("tr", *row) for row in rows))
    return tag("table", head, body, attributes=attributes)


def finite(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (JSON has no NaN or infinity)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite(v) for v in value]
    return value


def pretty_json(value: Any) -> str:
    """Indented, key-sorted JSON (non-finite floats as the strings Python writes for them)."""
    return json.dumps(value, indent=2, sort_keys=True, ensure_ascii=False)


def json_script(element_id: str, value: Any) -> Html:
    """``value`` as compact, key-sorted JSON in a ``<script type="application/json">``."""
    data = json.dumps(finite(value), sort_keys=True, separators=(",", ":"), allow_nan=False, ensure_ascii=True)
    data = data.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")
    return Html(f'<script type="application/json" id="{esc(element_id)}">{data}</script>')
