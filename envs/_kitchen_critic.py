"""Privileged episode summaries and the stand-in critic's diagnoses for ``kitchen``.

The summary is built from ``record_episode``'s per-step records (observation dict as lists
plus ``info``); only the offline stand-in critic sees it. The diagnosis names the failed
subtask, where the hand was and how far each joint got, in one or two sentences, with the
words the stand-in coder's dense terms are keyed on ("handle", "door", "far from the knob",
"knob").
"""

from __future__ import annotations

from typing import Any

import numpy as np

from envs import _kitchen_scene as scene

TRACE_POINTS = 8  # samples of the joint and hand trajectory kept in the summary
NEAR_M = 0.08     # the hand counts as having reached the handle / knob within this


def _xyz(v: np.ndarray) -> list[float]:
    return [round(float(x), 3) for x in v]


def episode_summary(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Privileged summary of a kitchen episode (angles in rad, positions in m, world frame)."""
    achieved = np.array([r["achieved_goal"] for r in records], dtype=float)
    door, knob, hand = achieved[:, 0], achieved[:, 1], achieved[:, 2:5]
    handle = scene.handle_position(door)
    to_handle = np.linalg.norm(hand - handle, axis=1)
    to_knob = np.linalg.norm(hand - scene.KNOB_POSITION_M, axis=1)
    last = records[-1].get("info", {})
    picks = np.linspace(0, len(records) - 1, min(TRACE_POINTS, len(records))).round()
    trace = [{"step": int(i) + 1, "door": round(float(door[int(i)]), 3),
              "knob": round(float(knob[int(i)]), 3), "hand": _xyz(hand[int(i)])}
             for i in picks]
    return {
        "steps": len(records),
        "success": bool(last.get("is_success", False)),
        "door_target": scene.MICROWAVE_TARGET_RAD, "knob_target": scene.KNOB_TARGET_RAD,
        "threshold": scene.COMPLETION_THRESHOLD_RAD,
        "door_end": round(float(door[-1]), 3), "door_most_open": round(float(door.min()), 3),
        "knob_end": round(float(knob[-1]), 3), "knob_most_on": round(float(knob.min()), 3),
        "microwave_done_step": int(last.get("microwave_done_step", -1)),
        "knob_done_step": int(last.get("knob_done_step", -1)),
        "order_violated": bool(last.get("order_violated", False)),
        "hand_start": _xyz(hand[0]), "hand_end": _xyz(hand[-1]),
        "handle_min_distance": round(float(to_handle.min()), 3),
        "handle_min_step": int(to_handle.argmin()) + 1,
        "hand_at_handle_min": _xyz(hand[to_handle.argmin()]),
        "handle_start": _xyz(handle[0]),
        "knob_min_distance": round(float(to_knob.min()), 3),
        "knob_min_step": int(to_knob.argmin()) + 1,
        "knob_end_distance": round(float(to_knob[-1]), 3),
        "knob_position": _xyz(scene.KNOB_POSITION_M),
        "trace": trace,
    }


def _door_diagnosis(s: dict[str, Any]) -> str:
    if s["handle_min_distance"] > NEAR_M:
        return (f"The hand never reached the microwave handle at {s['handle_start']}: it came "
                f"no closer than {s['handle_min_distance']:.2f} m (step {s['handle_min_step']}, "
                f"hand at {s['hand_at_handle_min']}), so the microwave stayed at "
                f"{s['door_end']:.2f} rad instead of opening to {s['door_target']:.2f} rad.")
    need = s["door_target"] + s["threshold"]
    return (f"The hand got to the microwave's grip ({s['handle_min_distance']:.2f} m at step "
            f"{s['handle_min_step']}) but the door only opened to {s['door_most_open']:.2f} rad "
            f"and ended at {s['door_end']:.2f} rad; it must swing out toward the robot to "
            f"{need:.2f} rad or further (target {s['door_target']:.2f}).")


def _knob_diagnosis(s: dict[str, Any]) -> str:
    where = f"(open since step {s['microwave_done_step']}, at {s['door_end']:.2f} rad)"
    if s["door_end"] > s["door_target"] + s["threshold"]:
        return (f"The microwave was opened at step {s['microwave_done_step']} but swung shut "
                f"again to {s['door_end']:.2f} rad by the end, and the episode needs the door "
                f"still open when the knob is on.")
    if s["knob_min_distance"] > NEAR_M:
        return (f"The microwave is open {where}, but the hand stayed far from the knob: it came "
                f"within {s['knob_min_distance']:.2f} m at best and ended at {s['hand_end']}, "
                f"{s['knob_end_distance']:.2f} m from the bottom-burner knob at "
                f"{s['knob_position']}.")
    need = s["knob_target"] + s["threshold"]
    return (f"The microwave is open {where} and the hand reached the bottom-burner knob "
            f"({s['knob_min_distance']:.2f} m at step {s['knob_min_step']}), but the knob only "
            f"turned to {s['knob_most_on']:.2f} rad; it must be rotated to {need:.2f} rad or "
            f"beyond (target {s['knob_target']:.2f}) by pushing its bar round the knob axis.")


def diagnose(summary: dict[str, Any]) -> str:
    """Stand-in critic: where and why a kitchen episode failed, in one or two sentences."""
    s = summary
    if s["success"]:
        return (f"The microwave opened at step {s['microwave_done_step']} and the knob was "
                f"turned on at step {s['knob_done_step']}; no failure to diagnose.")
    if s["order_violated"]:
        return (f"The bottom-burner knob was turned on at step {s['knob_done_step']} before the "
                f"microwave was open (its angle was still above "
                f"{s['door_target'] + s['threshold']:.2f} rad), so the subtasks came in the wrong "
                f"order; the knob must wait until the microwave is open.")
    if s["microwave_done_step"] < 0:
        return _door_diagnosis(s)
    return _knob_diagnosis(s)
