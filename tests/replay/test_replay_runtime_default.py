"""``replay`` uses the fast runtime by default (as ``drive`` does), on the command line and in the library, and
accepts ``--runtime fast``."""
from __future__ import annotations

import inspect

from bulletdrive.cli import build_parser, main
from bulletdrive.replay.replay import run_replay


def test_replay_defaults_to_the_fast_runtime() -> None:
    args = build_parser().parse_args(["replay", "log.mcap"])
    assert args.runtime == "fast" == inspect.signature(run_replay).parameters["runtime"].default
    assert build_parser().parse_args(["replay", "log.mcap", "--runtime", "fast"]).runtime == "fast"


def test_unknown_runtime_is_one_line(tmp_path, capsys) -> None:
    from tests.fuzz.corpus import Corpus

    log = Corpus(tmp_path / "c").log(frames=1)
    code = main(["replay", str(log), "--runtime", "warp-drive", "--controller", "none", "--quiet", "--out",
                 str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--runtime" in err[0] and "fast" in err[0]
    assert not (tmp_path / "o").exists()
