"""One train/ package holds every training driver; the former paths keep working for one
release with a DeprecationWarning, and importing it needs no torch."""

from __future__ import annotations

import importlib

import pytest
from conftest import modules_after


def test_the_drivers_live_in_train():
    train = importlib.import_module("overseg.train")
    from overseg.train import distill, hybrid

    assert train.train is distill.train and train.TrainConfig is distill.TrainConfig
    assert train.train_hybrid is hybrid.train_hybrid
    assert train.block_inputs is hybrid.block_inputs
    assert train.validate_hybrid is hybrid.validate_hybrid


def test_former_hybrid_train_names_warn_and_resolve():
    old = importlib.import_module("overseg.model.hybrid_train")
    from overseg.train import hybrid

    for name in old.MOVED:
        with pytest.warns(DeprecationWarning, match=f"model.hybrid_train.{name} is deprecated"):
            assert getattr(old, name) is getattr(hybrid, name)
    with pytest.raises(AttributeError):
        old.nothing_here  # noqa: B018


def test_train_main_alias_warns_and_is_the_cli():
    import overseg.train

    with pytest.warns(DeprecationWarning, match="overseg.train.main is deprecated"):
        main = overseg.train.main
    assert main is importlib.import_module("overseg.cli.train").main


def test_importing_train_needs_no_torch():
    mods = modules_after("import overseg.train")
    assert "torch" not in mods, "torch imported"
    assert not [m for m in mods if m.startswith("overseg.model")]
