"""Explaining a replay miss: the nearest recorded request and what differs from it."""

from __future__ import annotations

import difflib
from typing import Any


def _text(message: dict[str, Any]) -> str:
    content = message.get("content", "")
    if isinstance(content, str):
        return content
    return "\n".join(p.get("text", "") for p in content if p.get("type") == "text")


def _images(message: dict[str, Any]) -> list[str]:
    """The keys of a keyed message's images, as "sha256 <hex>" or "source <hex>"."""
    content = message.get("content", "")
    if isinstance(content, str):
        return []
    return [f"source {p['source']}" if "source" in p else f"sha256 {p['sha256']}"
            for p in content if p.get("type") == "image"]


def _similarity(a: dict[str, Any], b: dict[str, Any]) -> float:
    score = 2.0 * (a["model"] == b.get("model")) + (a["params"] == b.get("params"))
    score += (a["sample"] == b.get("sample")) + (a["context"] == b.get("context"))
    ma, mb = a["messages"], b.get("messages", [])
    if ma and mb:
        ratios = [difflib.SequenceMatcher(None, _text(x), _text(y)).quick_ratio()
                  for x, y in zip(ma, mb)]
        score += 3.0 * sum(ratios) / max(len(ma), len(mb))
    return score


def differences(asked: dict[str, Any], recorded: dict[str, Any], context_lines: int = 2) -> list:
    """Returns human-readable lines saying how ``asked`` differs from ``recorded``."""
    out = []
    if asked["model"] != recorded.get("model"):
        out.append(f"model: recorded '{recorded.get('model')}', asked '{asked['model']}'")
    for name in sorted(set(asked["params"]) | set(recorded.get("params", {}))):
        a, r = asked["params"].get(name), recorded.get("params", {}).get(name)
        if a != r:
            out.append(f"param {name}: recorded {r!r}, asked {a!r}")
    if asked["sample"] != recorded.get("sample"):
        out.append(f"sample index: recorded {recorded.get('sample')}, asked {asked['sample']}")
    if asked["context"] != recorded.get("context"):
        out.append(f"context hash: recorded {str(recorded.get('context'))[:12]}, "
                   f"asked {str(asked['context'])[:12]}")
    ma, mr = asked["messages"], recorded.get("messages", [])
    if len(ma) != len(mr):
        out.append(f"messages: recorded {len(mr)}, asked {len(ma)}")
    for i, (a, r) in enumerate(zip(ma, mr)):
        if _text(a) != _text(r):
            diff = difflib.unified_diff(_text(r).splitlines(), _text(a).splitlines(),
                                        "recorded", "asked", n=context_lines, lineterm="")
            lines = list(diff)[2:22]
            out.append(f"message {i} ({a.get('role')}) text differs:\n    "
                       + "\n    ".join(lines))
        for j, (ia, ir) in enumerate(zip(_images(a), _images(r))):
            if ia != ir:
                out.append(f"message {i} image {j}: recorded {ir[:19]}, asked {ia[:19]}")
        if len(_images(a)) != len(_images(r)):
            out.append(f"message {i}: recorded {len(_images(r))} images, "
                       f"asked {len(_images(a))}")
    return out


def describe_nearest(asked: dict[str, Any], recorded: list[dict[str, Any]]) -> str:
    """Returns the replay-miss message: what was asked and how the nearest record differs."""
    head = (f"replay miss: no recorded answer for this request to '{asked['model']}' "
            "(--fm-mode replay never calls a model).")
    if not recorded:
        return head + " The cache and cassettes are empty; record first with --fm-mode auto."
    nearest = max(recorded, key=lambda r: _similarity(asked, r))
    lines = differences(asked, nearest) or ["(no difference found in the keyed fields)"]
    return head + " Nearest recorded request differs in:\n  - " + "\n  - ".join(lines)
