"""The resume manifest of a tiled file run: its entries persist through save and reopen."""

from __future__ import annotations

from overseg.tiles.manifest import Manifest


def test_entries_persist_and_a_settings_change_clears_them(tmp_path):
    state = tmp_path / "state"
    m = Manifest(state, {"tile_size": 50.0}, resume=True)
    assert m.plan is None and m.graph is None and m.outputs == {}
    m.plan = {"tiles": 4}
    m.graph = "out/graph.npz"
    m.save()
    again = Manifest(state, {"tile_size": 50.0}, resume=True)
    assert again.plan == {"tiles": 4} and again.graph == "out/graph.npz"
    assert again.data["plan"] is again.plan
    fresh = Manifest(state, {"tile_size": 60.0}, resume=True)
    assert fresh.plan is None and fresh.graph is None
