"""Each slot's module -> ring transform, as stitching uses it.

The numbers come from `Slot.extrinsic()` in `hil.board`, the one place that turns the board file's rotations
into a transform; this module only lays them out (text for people, JSON for tools), with the ring -> tool-flange
transform beside them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hil.board import Board

DECIMALS = 6


def _rounded(m: np.ndarray) -> list[list[float]]:
    return [[round(float(v), DECIMALS) + 0.0 for v in row] for row in m]   # + 0.0 turns -0.0 into 0.0


def extrinsics_json(board: Board) -> dict[str, Any]:
    return {
        "board": board.name,
        "revision": board.revision,
        "frame": "ring",
        "module_frame": "x right, y boresight, z up",
        "slots": [
            {"slot": s.index, "angle_deg": s.angle_deg, "hub_port": s.hub_port,
             "boresight": [round(float(v), DECIMALS) + 0.0 for v in s.boresight()],
             "module_to_ring": _rounded(s.extrinsic())}
            for s in board.slots
        ],
        "ring_to_flange": _rounded(board.ring.ring_to_flange()),
    }


def extrinsics_text(board: Board) -> str:
    def matrix(m: list[list[float]]) -> list[str]:
        return ["  [" + " ".join(f"{v:10.6f}" for v in row) + "]" for row in m]

    data = extrinsics_json(board)
    out = [f"# {board.name} rev {board.revision}: module -> ring frame (module: {data['module_frame']})"]
    for s in data["slots"]:
        out.append(f"slot {s['slot']}  angle {s['angle_deg']:g} deg  hub port {s['hub_port']}")
        out += matrix(s["module_to_ring"])
    out.append("ring -> tool flange")
    out += matrix(data["ring_to_flange"])
    return "\n".join(out) + "\n"
