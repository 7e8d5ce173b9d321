"""The emulated tablet's browser: fetch the page ALTabletService shows, and answer it.

`fetch_page` is what Pepper's tablet does on `showWebview(url)`: an HTTP GET
that must return 200 and an HTML page (else the emulator's showWebview returns
False, as the real one does when the page cannot load). A page from the
study's tablet server carries its form as `var PAGE = {...};` (token,
questionnaire, item ids, scale, SAM dimensions); `post_answers` sends exactly
the JSON the page's own script posts to `/answer`.

How the simulated person answers (`answer_page`): a SAM item gets
`sim.expression.sam` of the person's felt valence or arousal; any other item
`round(mid + 0.5 * half_range * valence + noise)` (noise N(0, 0.5)), clipped
to the scale: a plain mood-driven stand-in, enough to exercise the server.
"""

from __future__ import annotations

import json
import re
import urllib.error
import urllib.request
from typing import Any
from urllib.parse import urlsplit

import numpy as np

PAGE_DATA = re.compile(r"var PAGE = (\{.*?\});</script>", re.S)


def fetch_page(url: str, timeout_s: float = 5.0) -> str | None:
    """The page's HTML, or None unless it answered 200 with text/html."""
    try:
        with urllib.request.urlopen(url, timeout=timeout_s) as resp:
            ctype = resp.headers.get("Content-Type", "")
            if resp.status != 200 or not ctype.startswith("text/html"):
                return None
            return str(resp.read().decode("utf-8", errors="replace"))
    except (urllib.error.URLError, OSError, ValueError):
        return None


def page_data(html: str) -> dict[str, Any] | None:
    """The form a study page embeds (None for any other page)."""
    match = PAGE_DATA.search(html)
    if match is None:
        return None
    try:
        data = json.loads(match.group(1).replace("<\\/", "</"))
    except json.JSONDecodeError:
        return None
    if not isinstance(data, dict) or not isinstance(data.get("token"), str):
        return None
    return data


def answer_page(
    data: dict[str, Any], valence: float, arousal: float, rng: np.random.Generator
) -> dict[str, int]:
    """The simulated person's answer to every item of the form (module doc)."""
    from sim.expression import sam

    lo, hi = int(data.get("min", 1)), int(data.get("max", 5))
    dims: dict[str, str] = data.get("dimensions", {})
    out: dict[str, int] = {}
    for item in data.get("items", []):
        dim = dims.get(item)
        if dim == "valence":
            out[item] = sam(valence, rng)
        elif dim == "arousal":
            out[item] = sam(arousal, rng)
        else:
            mid, half = (lo + hi) / 2.0, (hi - lo) / 2.0
            value = mid + 0.5 * half * valence + float(rng.normal(0.0, 0.5))
            out[item] = int(np.clip(round(value), lo, hi))
    return out


def post_answers(page_url: str, data: dict[str, Any], answers: dict[str, int]) -> int:
    """POST the form's JSON to the page's server; returns the HTTP status."""
    parts = urlsplit(page_url)
    body = json.dumps({"token": data["token"], "answers": answers}).encode("utf-8")
    request = urllib.request.Request(
        f"{parts.scheme}://{parts.netloc}/answer",
        data=body,
        headers={"Content-Type": "application/json"},
        method="POST",
    )
    try:
        with urllib.request.urlopen(request, timeout=10) as resp:
            return int(resp.status)
    except urllib.error.HTTPError as exc:
        return int(exc.code)
    except (urllib.error.URLError, OSError):
        return 0
