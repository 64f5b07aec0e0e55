"""Every command declares its arguments, checks, inputs and outputs the same way
(:class:`overseg.cli.Command`), and every command that writes gets the pre-flight output
checks before any work."""

from __future__ import annotations

import argparse
import ast
from pathlib import Path

import pytest
from overseg import cli
from overseg.cli import registry

CLI_DIR = Path(cli.__file__).parent

#: the least arguments of each command that name its output(s)
MINIMAL = {
    "segment": ["in.laz", "-o", "out.laz"],
    "render": ["in.laz", "-o", "out.png"],
    "demo": ["-o", "demo"],
    "colorize": ["in.laz", "-o", "out.laz"],
    "view": ["in.laz", "-o", "out.html"],
    "build-dataset": ["synthetic:urban", "-o", "ds"],
    "show-sample": ["ds", "0", "-o", "s.png"],
    "train": ["ds", "-o", "run"],
    "evaluate": ["synthetic:urban", "--json", "r.json"],
}


def _parse(name: str, args: list[str], tmp_path: Path) -> argparse.Namespace:
    argv = [a if a.startswith("-") or a.isdigit() or ":" in a else str(tmp_path / a)
            for a in args]
    return cli.build_parser().parse_args([name, *argv])


def test_every_command_is_in_the_registry_and_the_parser():
    names = [c.name for c in cli.COMMANDS]
    assert sorted(names) == sorted(MINIMAL)
    assert len(set(names)) == len(names)
    sub = next(a for a in cli.build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert list(sub.choices) == names
    assert all(isinstance(c, cli.Command) for c in cli.COMMANDS)


@pytest.mark.parametrize("name", sorted(MINIMAL))
def test_every_writing_command_declares_its_outputs(name, tmp_path):
    cmd = registry.get(name)
    args = _parse(name, MINIMAL[name], tmp_path)
    assert args.command_spec is cmd
    outs = list(cmd.outputs(args))
    assert outs and all(isinstance(o, cli.Output) for o in outs)
    assert all(o.option.startswith("-") for o in outs)


def test_commands_are_imported_not_discovered():
    """The registry imports the command modules; no string list and importlib (preload.py
    imports third-party libraries by name in the pre-flight, not commands)."""
    for path in CLI_DIR.glob("*.py"):
        if path.name == "preload.py":
            continue
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names]
                mod = getattr(node, "module", None) or ""
                assert "importlib" not in names and not mod.startswith("importlib"), path
    with pytest.warns(DeprecationWarning):
        assert cli.CLI_MODULES


def _rc(argv: list[str]) -> int:
    """The exit code of ``overseg ARGV`` (argparse errors exit through SystemExit)."""
    try:
        return cli.main(argv)
    except SystemExit as exc:
        return int(exc.code)


def _one_line(capsys) -> str:
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1, err
    return err[0]


def test_evaluate_outputs_are_checked_before_the_evaluation(tmp_path, capsys):
    missing = tmp_path / "no" / "r.json"
    assert cli.main(["evaluate", "synthetic:urban:2000", "--json", str(missing)]) == 2
    assert "folder" in _one_line(capsys) and not missing.parent.exists()
    same = tmp_path / "r.txt"
    rc = cli.main(["evaluate", "synthetic:urban:2000", "--json", str(same), "--markdown",
                   str(same)])
    assert rc == 2 and "collide" in _one_line(capsys)
    rc = cli.main(["evaluate", str(tmp_path / "none.laz"), "--json", str(tmp_path / "r.json")])
    assert rc == 2 and "none.laz: no such file" in _one_line(capsys)
    rc = cli.main(["evaluate", "synthetic:urban:2000", "--curves", str(tmp_path / "c.jpg")])
    assert rc == 2 and ".png" in _one_line(capsys)


def test_evaluate_protocol_options_are_checked_by_their_argument_types(capsys):
    assert _rc(["evaluate", "synthetic:urban:2000", "--grid", "0"]) == 2
    assert "--grid" in _one_line(capsys)
    assert _rc(["evaluate", "synthetic:urban:2000", "--k", "0"]) == 2
    assert "--k" in _one_line(capsys)
    assert _rc(["evaluate", "synthetic:urban:2000", "--threads", "-1"]) == 2
    assert "--threads" in _one_line(capsys)


def test_evaluate_defaults_are_the_protocol_constants():
    import inspect

    from overseg import baselines, evaluate, protocol

    args = cli.build_parser().parse_args(["evaluate", "synthetic:urban"])
    assert (args.grid, args.k) == (protocol.DEFAULT_GRID, protocol.DEFAULT_K)
    assert args.tolerance == protocol.COUNT_TOLERANCE
    # the count tolerance has one home: the comparison, the held-back runs and the baselines
    for fn in (evaluate.evaluate, evaluate.evaluate_heldout, baselines.run, baselines.bisect_count):
        assert inspect.signature(fn).parameters["tolerance"].default is protocol.COUNT_TOLERANCE


def test_train_inputs_and_outputs_are_checked_before_training(tmp_path, capsys):
    ds = tmp_path / "ds"
    assert cli.main(["train", str(ds), "-o", str(tmp_path / "run")]) == 2
    assert "ds: no such folder" in _one_line(capsys)
    ds.mkdir()
    run = tmp_path / "run"
    run.write_text("a file")
    assert cli.main(["train", str(ds), "-o", str(run)]) == 2
    assert "not a folder" in _one_line(capsys)
    assert _rc(["train", str(ds), "-o", str(tmp_path / "r2"), "--epochs", "0"]) == 2
    assert "--epochs" in _one_line(capsys)
    rc = cli.main(["train", str(ds), str(ds), "-o", str(tmp_path / "r2")])
    assert rc == 2
    assert _one_line(capsys) == (
        "overseg train: error: several datasets need --backbone hybrid or boundary"
    )
    assert not (tmp_path / "r2").exists()


def test_show_sample_checks_its_folder_and_picture(tmp_path, capsys):
    assert cli.main(["show-sample", str(tmp_path / "ds"), "0", "-o", str(tmp_path / "s.png")]) == 2
    assert "no such folder" in _one_line(capsys)
    (tmp_path / "ds").mkdir()
    assert cli.main(["show-sample", str(tmp_path / "ds"), "0", "-o", str(tmp_path / "s.jpg")]) == 2
    assert ".png" in _one_line(capsys)


def test_build_dataset_checks_its_folder_and_scheduler(tmp_path, capsys):
    taken = tmp_path / "ds"
    taken.write_text("a file")
    assert cli.main(["build-dataset", "synthetic:urban:2000", "-o", str(taken), "-q"]) == 2
    assert "not a folder" in _one_line(capsys)
    rc = cli.main(["build-dataset", "synthetic:urban:2000", "-o", str(tmp_path / "d2"), "-q",
                   "--scheduler", "not an address"])
    assert rc == 2 and "--scheduler" in _one_line(capsys)
    assert _rc(["build-dataset", "synthetic:urban:2000", "-o", str(tmp_path / "d2"),
                "--threads", "-2"]) == 2
    assert "--threads" in _one_line(capsys)
    assert not (tmp_path / "d2").exists()


def test_threads_are_capped_the_same_way_for_every_command(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("OVERSEG_MAX_THREADS", raising=False)
    from overseg.validation import usable_cores

    args = _parse("evaluate", MINIMAL["evaluate"] + ["--threads", "100000"], tmp_path)
    cli.preflight(args.command_spec, args)
    assert args.threads == usable_cores()
    assert "usable cores" in capsys.readouterr().err


def test_train_without_torch_names_the_extra_before_anything_else(tmp_path):
    import subprocess
    import sys

    from conftest import subprocess_env

    code = ("import sys; sys.modules['torch'] = None; from overseg.cli import main; "
            f"sys.exit(main(['train', {str(tmp_path / 'none')!r}, '-o', "
            f"{str(tmp_path / 'run')!r}]))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env=subprocess_env(), timeout=120)
    assert r.returncode == 2, r.stderr
    assert 'pip install "overseg[learned]"' in r.stderr and "Traceback" not in r.stderr
