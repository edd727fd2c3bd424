"""Requests to foundation models and their cache keys (DESIGN.md section 4).

Key = SHA-256 of the canonical JSON of {model, messages with every image replaced by its
key, sampling params, sample index, context hash}. Canonical JSON sorts keys and uses fixed
separators, so the same request always hashes the same.

An image's key is the SHA-256 of its PNG bytes, unless it comes as a ``Frame`` that names
what rendered it (the task, the episode's seed and actions, the frame size): then that, so a
renderer that draws a pixel differently on another CPU asks the same request (the model still
receives the pixels).
"""

from __future__ import annotations

import base64
import hashlib
import io
import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

ROLES = ("coder", "critic", "policy", "planner")


# Every store keeps an entry under ENTRY_PREFIX + its cache key and its counters under
# STAT_PREFIX + their name (the diskcache folder and the Redis namespace alike).
ENTRY_PREFIX = "entry:"
STAT_PREFIX = "stat:"


def canonical_json(obj: Any) -> str:
    """Returns the canonical JSON text of ``obj`` (sorted keys, no spaces, UTF-8)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False)


def sha256_hex(data: bytes | str) -> str:
    """Returns the SHA-256 of ``data`` as hex."""
    return hashlib.sha256(data.encode() if isinstance(data, str) else data).hexdigest()


@dataclass(frozen=True)
class Frame:
    """A rendered frame keyed by what rendered it rather than by its pixels."""

    pixels: np.ndarray
    """(H, W, 3) uint8 pixels, as sent to a model."""
    source: str
    """SHA-256 of the simulator inputs that rendered it (``envs.base.frame_source``)."""


Image = bytes | np.ndarray | Frame
"""A frame given to a request: PNG bytes, an (H, W, 3) uint8 array, or a ``Frame``."""


def image_key(image: Image, png: bytes) -> dict[str, str]:
    """Returns how an image appears in a keyed request: its source, else its PNG's hash."""
    if isinstance(image, Frame):
        return {"source": image.source}
    return {"sha256": sha256_hex(png)}


def to_png(image: Image) -> bytes:
    """Returns PNG bytes for a frame given as PNG bytes, an (H, W, 3) uint8 array or a
    ``Frame``."""
    if isinstance(image, Frame):
        image = image.pixels
    if isinstance(image, (bytes, bytearray)):
        if not bytes(image[:8]) == b"\x89PNG\r\n\x1a\n":
            raise ValueError("image bytes are not a PNG")
        return bytes(image)
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.asarray(image, dtype=np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def attach_images(messages: Sequence[dict[str, Any]], images: Sequence[bytes]) -> list[dict]:
    """Returns the messages with PNG images appended to the last user message as data URLs.

    OpenAI-shaped content parts (``{"type": "image_url", "image_url": {"url": ...}}``),
    which litellm passes to every vision provider.
    """
    out = [dict(m) for m in messages]
    if not images:
        return out
    last_user = max((i for i, m in enumerate(out) if m.get("role") == "user"), default=None)
    if last_user is None:
        raise ValueError("images need a user message to attach to")
    content = out[last_user]["content"]
    parts = [{"type": "text", "text": content}] if isinstance(content, str) else list(content)
    for png in images:
        url = "data:image/png;base64," + base64.b64encode(png).decode()
        parts.append({"type": "image_url", "image_url": {"url": url}})
    out[last_user]["content"] = parts
    return out


def images_in(messages: Sequence[dict[str, Any]]) -> list[bytes]:
    """Returns the PNG bytes of every image attached to ``messages`` as a data URL, in order
    (what ``attach_images`` added; what a vision model receives)."""
    found = []
    for message in messages:
        content = message.get("content")
        for part in content if isinstance(content, list) else ():
            url = part.get("image_url", {}).get("url", "") if part.get("type") == "image_url" \
                else ""
            if url.startswith("data:image/png;base64,"):
                found.append(base64.b64decode(url.split(",", 1)[1]))
    return found


def _keyed_content(content: Any) -> Any:
    """Replaces every image part of a message's content with the hash of its PNG bytes."""
    if isinstance(content, str):
        return content
    parts = []
    for part in content:
        if part.get("type") == "image_url":
            url = part["image_url"]["url"]
            png = base64.b64decode(url.split(",", 1)[1]) if url.startswith("data:") else url
            parts.append({"type": "image", "sha256": sha256_hex(png)})
        else:
            parts.append(part)
    return parts


def key_request(model: str, messages: Sequence[dict[str, Any]], params: dict[str, Any],
                sample: int = 0, context: Any = None,
                image_keys: Sequence[dict[str, str]] = ()) -> dict[str, Any]:
    """Returns the request as it is hashed: images and context reduced to hashes.

    ``image_keys`` (``image_key``) stand for the frames that ``attach_images`` will add to
    the last user message; keying them directly avoids base64-encoding frames on a cache hit.
    """
    keyed = [{**m, "content": _keyed_content(m["content"])} for m in messages]
    if image_keys:
        last_user = max((i for i, m in enumerate(keyed) if m.get("role") == "user"), default=None)
        if last_user is None:
            raise ValueError("images need a user message to attach to")
        content = keyed[last_user]["content"]
        parts = [{"type": "text", "text": content}] if isinstance(content, str) else content
        keyed[last_user]["content"] = parts + [{"type": "image", **k} for k in image_keys]
    return {
        "model": model,
        "messages": keyed,
        "params": dict(sorted(params.items())),
        "sample": int(sample),
        "context": None if context is None else sha256_hex(canonical_json(context)),
    }


def cache_key(request: dict[str, Any]) -> str:
    """Returns the cache key of a keyed request."""
    return sha256_hex(canonical_json(request))
