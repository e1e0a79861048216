"""Exit codes (docs/formats.md): an exception inside perception mid-replay, mid-drive and mid-eval is exit 3
with one line naming a crash log written outside --out, and leaves ``complete: false`` and no file that claims
to be whole; a run that ended early is exit 1 with ``*.partial`` files."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from bulletdrive.cli import main
from bulletdrive.sim.camera import Camera


class _Boom(RuntimeError):
    pass


def _one_line(err: str) -> str:
    lines = [ln.split("\r")[-1] for ln in err.split("\n")]
    lines = [ln for ln in lines if ln.strip() and not ln.startswith("WARNING ")]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def _crash_log(line: str, out: Path) -> str:
    assert "internal error: _Boom: perception exploded" in line
    path = Path(line.rsplit("traceback in ", 1)[1].rstrip(")"))
    assert path.is_file() and out.resolve() not in path.resolve().parents
    text = path.read_text()
    assert "Traceback (most recent call last)" in text and "_Boom: perception exploded" in text
    return text


@pytest.fixture(autouse=True)
def _crash_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("BULLETDRIVE_CRASH_DIR", str(tmp_path / "crash"))


def _raising_after(n: int, inner_factory):
    """A perception factory whose pipeline raises on frame ``n`` (0-based)."""

    def factory(*args, **kwargs):
        inner = inner_factory(*args, **kwargs)

        class Exploding:
            def __init__(self):
                self.calls = 0

            def __getattr__(self, name):
                return getattr(inner, name)

            def process(self, *a, **kw):
                self.calls += 1
                if self.calls > n:
                    raise _Boom("perception exploded")
                return inner.process(*a, **kw)

        return Exploding()

    return factory


def test_crash_mid_replay_is_exit_3_with_partial_outputs(tmp_path, capsys, monkeypatch) -> None:
    from bulletdrive.replay import replay as rp
    from bulletdrive.replay.record import McapRecorder

    from tests.replay.conftest import FakePerception, road_frame

    cam = Camera(width=96, height=72)
    log = tmp_path / "run.mcap"
    with McapRecorder(log, cam) as rec:
        for i in range(6):
            rec.write_image(0.1 * i, road_frame(cam, 0.0, 0.0, 0.0, seed=i))
    out = tmp_path / "o"
    out.mkdir()
    (out / "frames.csv").write_text("stale,from,an,earlier,run\n")  # must not survive as if whole
    monkeypatch.setattr(rp, "_make_perception",
                        _raising_after(3, lambda factory, model, cam, runtime, prof: FakePerception(cam)))
    code = main(["replay", str(log), "--out", str(out), "--controller", "none", "--quiet"])
    line = _one_line(capsys.readouterr().err)
    assert code == 3
    _crash_log(line, out)
    m = json.loads((out / "metrics.json").read_text())
    assert m["complete"] is False and "internal error at frame 3" in m["error"] and m["frames"] == 3
    assert not (out / "frames.csv").exists() and not (out / "annotated.mcap").exists()
    assert len((out / "frames.csv.partial").read_text().splitlines()) == 4
    assert (out / "annotated.mcap.partial").is_file()


def test_crash_mid_drive_is_exit_3(tmp_path, capsys, monkeypatch) -> None:
    import bulletdrive.perception as perception

    report = tmp_path / "r"
    report.mkdir()
    (report / "report.md").write_text("# an earlier, complete report\n")
    monkeypatch.setattr(perception, "make_perception", _raising_after(4, perception.make_perception))
    code = main(["drive", "--model", "oracle", "--agents", "0", "--distance", "40", "--quiet", "--report",
                 str(report), "--record", str(tmp_path / "run.mcap")])
    line = _one_line(capsys.readouterr().err)
    assert code == 3
    _crash_log(line, report)
    m = json.loads((report / "metrics.json").read_text())
    assert m["complete"] is False and m["completed"] is False and "_Boom" in m["error"]
    assert sorted(p.name for p in report.iterdir()) == ["metrics.json"]
    assert not (tmp_path / "run.mcap").exists() and not list(tmp_path.glob(".run.mcap*"))


def test_crash_mid_eval_is_exit_3(tmp_path, capsys, monkeypatch) -> None:
    import bulletdrive.perception.evaluate as ev

    from tests.perception.test_perception_eval import _write_dataset

    data = tmp_path / "ds"
    _write_dataset(data, Camera(width=160, height=120))
    out = tmp_path / "ev"
    assert main(["eval", "--model", "oracle", "--data", str(data), "--out", str(out), "--quiet", "--limit", "4"]) == 0
    assert json.loads((out / "metrics.json").read_text())["complete"] is True
    capsys.readouterr()
    monkeypatch.setattr(ev, "make_perception", _raising_after(5, ev.make_perception))
    code = main(["eval", "--model", "oracle", "--data", str(data), "--out", str(out), "--quiet"])
    line = _one_line(capsys.readouterr().err)
    assert code == 3
    _crash_log(line, out)
    m = json.loads((out / "metrics.json").read_text())
    assert m["complete"] is False and "at frame 5" in m["error"] and m["frames"] == 5
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json"]  # the earlier run's files are gone


def test_crash_log_falls_back_to_the_temp_folder(tmp_path, capsys, monkeypatch) -> None:
    from bulletdrive.errors import write_crash_log

    blocker = tmp_path / "file"
    blocker.write_text("x")
    monkeypatch.setenv("BULLETDRIVE_CRASH_DIR", str(blocker / "crash"))  # under a file: cannot be created
    try:
        raise _Boom("perception exploded")
    except _Boom as e:
        path = write_crash_log(e, "replay", [])
    assert path is not None and path.is_file() and "bulletdrive-crash" in str(path)
    path.unlink()
