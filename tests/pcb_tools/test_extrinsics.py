import numpy as np

from hil.board import load_board
from pcb_tools.extrinsics import extrinsics_json, extrinsics_text


def test_the_json_transforms_are_the_ones_stitching_uses():
    board = load_board()
    data = extrinsics_json(board)
    assert [s["slot"] for s in data["slots"]] == [s.index for s in board.slots]
    for entry, slot in zip(data["slots"], board.slots, strict=True):
        np.testing.assert_allclose(entry["module_to_ring"], slot.extrinsic(), atol=1e-6)
    np.testing.assert_allclose(data["ring_to_flange"], board.ring.ring_to_flange(), atol=1e-6)


def test_each_module_sits_on_the_ring_looking_outward_at_its_slot_angle():
    board = load_board()
    for entry in extrinsics_json(board)["slots"]:
        m = np.array(entry["module_to_ring"])
        np.testing.assert_allclose(m[:3, :3] @ m[:3, :3].T, np.eye(3), atol=1e-6)     # a rotation
        origin = m[:3, 3]
        assert abs(np.linalg.norm(origin) - board.ring.radius_m) < 1e-5
        assert abs(origin[1]) < 1e-9                                                   # in the ring's plane
        np.testing.assert_allclose(m[:3, 1], origin / np.linalg.norm(origin), atol=1e-4)  # boresight radial
    a0, a1 = (np.array(e["module_to_ring"])[:3, 1] for e in extrinsics_json(board)["slots"][:2])
    assert abs(np.degrees(np.arccos(np.clip(a0 @ a1, -1, 1))) - 60) < 1e-3


def test_the_text_lists_every_slot_with_its_matrix():
    text = extrinsics_text(load_board())
    assert text.count("slot ") == 6 and "ring -> tool flange" in text
    assert "-0.000000" not in text
