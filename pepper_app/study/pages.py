"""The tablet pages, rendered from the package's page files and a questionnaire.

`pages/page.html` is the template (placeholders `{{NAME}}`), `pages/app.js`
(ES5, no build step) and `pages/style.css` are served as they are, and
`pages/thanks.html` ends every questionnaire. Likert questionnaires show every
item on one short scroll with a row of large buttons each; the SAM page shows
one row of nine targets per dimension: five manikins (values 1, 3, 5, 7, 9)
drawn here as SVG (the project's own figures) and the four spaces between them.
Left is 1 (unpleasant / calm), right is 9 (pleasant / excited).
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path

from pepper_app.study.questionnaires import Item, Questionnaire

PAGES_DIR = Path(__file__).with_name("pages")
STATIC_FILES = {"app.js": "application/javascript", "style.css": "text/css"}


def page_file(name: str) -> str:
    """The text of one of the study's shipped page files (`PAGES_DIR`)."""
    return (PAGES_DIR / name).read_text(encoding="utf-8")


def manikin_svg(dimension: str, level: int) -> str:
    """One SAM figure: `level` 0..4 from unpleasant to pleasant, or calm to excited."""
    mouth_curve = (-14, -7, 0, 7, 14)[level]
    parts = [
        "<svg xmlns='http://www.w3.org/2000/svg' viewBox='0 0 100 120' aria-hidden='true'>",
        "<rect x='28' y='58' width='44' height='50' rx='16' fill='#f4d7a1' stroke='#333'"
        " stroke-width='2'/>",
        "<line x1='28' y1='70' x2='10' y2='88' stroke='#333' stroke-width='3'/>",
        "<line x1='72' y1='70' x2='90' y2='88' stroke='#333' stroke-width='3'/>",
        "<circle cx='50' cy='32' r='24' fill='#f4d7a1' stroke='#333' stroke-width='2'/>",
    ]
    if dimension == "arousal":
        eye = (1, 2, 3, 4, 5)[level]
        parts.append(f"<ellipse cx='41' cy='28' rx='3' ry='{eye}' fill='#333'/>")
        parts.append(f"<ellipse cx='59' cy='28' rx='3' ry='{eye}' fill='#333'/>")
        if level > 0:
            r = 4 + 4 * level
            spikes = []
            for k in range(8):
                a = k * math.pi / 4
                spikes.append(
                    f"<line x1='50' y1='83' x2='{50 + r * math.cos(a):.1f}'"
                    f" y2='{83 + r * math.sin(a):.1f}' stroke='#c0392b' stroke-width='2'/>"
                )
            parts.extend(spikes)
            parts.append(f"<circle cx='50' cy='83' r='{r / 2:.1f}' fill='#e74c3c'/>")
        parts.append("<path d='M 40 42 Q 50 46 60 42' stroke='#333' fill='none' stroke-width='2'/>")
    else:
        parts.append("<circle cx='41' cy='28' r='3' fill='#333'/>")
        parts.append("<circle cx='59' cy='28' r='3' fill='#333'/>")
        parts.append(
            f"<path d='M 38 44 Q 50 {44 + mouth_curve} 62 44' stroke='#333' fill='none'"
            " stroke-width='2.5'/>"
        )
    parts.append("</svg>")
    return "".join(parts)


def _likert_item(q: Questionnaire, item: Item, number: int) -> str:
    anchors = q.anchors_of(item)
    cells = []
    for v in range(q.minimum, q.maximum + 1):
        label = html.escape(anchors.get(v, ""))
        cells.append(
            f"<div class='choice' data-item='{item.id}' data-value='{v}' id='{item.id}-{v}'>"
            f"<span class='value'>{v}</span>{label}</div>"
        )
    return (
        f"<div class='item' id='item-{item.id}'><div class='text'>{number}. "
        f"{html.escape(item.text)}</div><div class='choices'>{''.join(cells)}</div></div>"
    )


def _sam_item(q: Questionnaire, item: Item) -> str:
    anchors = q.anchors_of(item)
    cells = []
    for v in range(q.minimum, q.maximum + 1):
        step = v - q.minimum
        if step % 2 == 0:
            body = manikin_svg(item.dimension or "valence", min(4, step // 2))
            cls = "choice"
        else:
            body = "<span class='value'>&middot;</span>"
            cls = "choice between"
        cells.append(
            f"<div class='{cls}' data-item='{item.id}' data-value='{v}' id='{item.id}-{v}'"
            f" title='{v}'>{body}</div>"
        )
    left = html.escape(anchors.get(q.minimum, ""))
    right = html.escape(anchors.get(q.maximum, ""))
    return (
        f"<div class='item' id='item-{item.id}'><div class='text'>{html.escape(item.text)}</div>"
        f"<div class='choices'>{''.join(cells)}</div>"
        f"<div class='ends'><span>{left}</span><span class='right'>{right}</span></div></div>"
    )


def render_questionnaire(q: Questionnaire, token: str) -> str:
    """The page for one questionnaire, carrying its one-time token."""
    if q.widget == "sam":
        items = "".join(_sam_item(q, item) for item in q.items)
    else:
        items = "".join(_likert_item(q, item, n) for n, item in enumerate(q.items, 1))
    data = {
        "token": token,
        "questionnaire": q.id,
        "items": list(q.item_ids),
        "required": True,
        "min": q.minimum,
        "max": q.maximum,
        "dimensions": {i.id: i.dimension for i in q.items if i.dimension},
    }
    # Safe inside <script>: no "</" can close the tag early.
    page_json = json.dumps(data).replace("</", "<\\/")
    values = {
        "TITLE": html.escape(q.title),
        "KIND": "sam" if q.widget == "sam" else "likert",
        "INSTRUCTIONS": html.escape(q.instructions),
        "ITEMS": items,
        "SUBMIT": "Done",
        "PAGE_JSON": page_json,
    }
    text = page_file("page.html")
    for key, value in values.items():
        text = text.replace("{{" + key + "}}", value)
    return text


def render_error(message: str) -> str:
    """A page that says why it cannot show the questionnaire (e.g. a stale link)."""
    return (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>Not available</title>"
        "<link rel='stylesheet' href='/static/style.css'></head><body><div id='page'>"
        f"<h1>This page is not available</h1><p class='error'>{html.escape(message)}</p>"
        "</div></body></html>"
    )
