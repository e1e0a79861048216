"""bulletdrive.io: atomic outputs fsync the file and its folder and leave nothing behind on failure; output
paths that cannot be written are refused before any work; JSON input is depth-capped."""
from __future__ import annotations

import os

import pytest

from bulletdrive import io as bio
from bulletdrive.errors import BadInput


def test_atomic_output_fsyncs_file_and_folder(tmp_path, monkeypatch) -> None:
    synced: list[str] = []
    real = os.fsync

    def spy(fd: int) -> None:
        synced.append(os.readlink(f"/proc/self/fd/{fd}"))
        real(fd)

    monkeypatch.setattr(os, "fsync", spy)
    target = tmp_path / "sub" / "a.bin"
    with bio.atomic_output(target) as tmp:
        tmp.write_bytes(b"hello")
        assert not target.exists()
    assert target.read_bytes() == b"hello"
    assert any(s.startswith(str(tmp_path / "sub" / ".a.bin.")) for s in synced)  # the file, before the rename
    assert str(tmp_path / "sub") in synced  # the folder, after it
    assert oct(target.stat().st_mode & 0o777) != oct(0o600)


def test_atomic_output_failure_leaves_the_old_file(tmp_path) -> None:
    target = tmp_path / "a.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with bio.atomic_output(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed")
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]


@pytest.mark.parametrize("make,needle", [
    (lambda d: d / "f", "is a file"),
    (lambda d: d / "f" / "x", "is a file"),
    (lambda d: d / "f" / "x" / "y", "is a file"),
    (lambda d: "/proc/bulletdrive-test/out", "/proc"),
    (lambda d: "/sys/bulletdrive", "/sys"),
])
def test_unwritable_outputs_are_refused(tmp_path, make, needle) -> None:
    (tmp_path / "f").write_text("a file")
    with pytest.raises(BadInput) as e:
        bio.check_output_path(make(tmp_path), "--out", folder=True)
    assert needle in str(e.value) and "--out" in str(e.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]  # the probe left nothing


def test_output_kinds(tmp_path) -> None:
    (tmp_path / "f").write_text("x")
    assert bio.check_output_path(tmp_path / "f", folder=False) == tmp_path / "f"
    assert bio.check_output_path(tmp_path / "f", folder=None) == tmp_path / "f"
    with pytest.raises(BadInput, match="is a folder"):
        bio.check_output_path(tmp_path, folder=False)
    assert bio.check_output_path(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()


def test_json_depth_cap_and_constants() -> None:
    assert bio.json_depth('{"a": "[[[[", "b": [[1]]}') == 3
    assert bio.loads_json("[" * 64 + "]" * 64, "x") is not None
    with pytest.raises(BadInput, match="nested 10000 levels deep"):
        bio.loads_json("[" * 10_000 + "]" * 10_000, "x.json")
    with pytest.raises(BadInput, match="NaN is not a JSON number"):
        bio.loads_json('{"a": NaN}', "x.json")
    with pytest.raises(BadInput, match="UTF-8"):
        bio.loads_json(b"\xff\xfe", "x.json")


def test_library_calls_reject_what_the_cli_rejects(tmp_path) -> None:
    """run_replay / run_generate / run_eval / run_drive refuse an unwritable output themselves (no CLI)."""
    from bulletdrive.drive.runner import run_drive
    from bulletdrive.perception.evaluate import run_eval
    from bulletdrive.replay.replay import run_replay
    from bulletdrive.track.commands import run_generate

    blocker = tmp_path / "f"
    blocker.write_text("x")
    calls = [
        lambda: run_replay(tmp_path / "no.mcap", out=blocker / "o"),
        lambda: run_replay(tmp_path / "no.mcap", out=tmp_path / "o", camera_height_m=float("nan")),
        lambda: run_generate(out=blocker / "t", preset="track7"),
        lambda: run_eval("oracle", tmp_path, out="/proc/bulletdrive/e"),  # refused before the data is read
        lambda: run_drive(model="oracle", report=blocker),
    ]
    for call, needle in zip(calls, ["is a file", "--camera-height-m", "is a file", "/proc", "exists and is a file"]):
        with pytest.raises(BadInput, match=needle):
            call()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]


def test_close_or_abort_writers_leave_nothing_on_an_exception(tmp_path) -> None:
    import contextlib

    import numpy as np

    from bulletdrive.replay.record import McapRecorder
    from bulletdrive.sim.camera import Camera
    from bulletdrive.video import VideoSink

    frame = np.zeros((64, 96, 3), np.uint8)
    writers = [
        ("log.mcap", lambda p: McapRecorder(p, Camera().scaled(96, 64)), lambda w: w.write_image(0.0, frame)),
        ("clip.mp4", lambda p: VideoSink(p, fps=10.0), lambda w: w.write(frame)),
    ]
    for name, make, write in writers:
        for ok in (True, False):
            path = tmp_path / f"{ok}-{name}"
            writer = make(path)
            assert isinstance(writer, bio.CloseOrAbort)
            with contextlib.nullcontext() if ok else pytest.raises(RuntimeError):
                with writer as w:
                    assert w is writer
                    write(w)
                    if not ok:
                        raise RuntimeError("stop")
            assert path.exists() == ok, path  # closed whole, or aborted
            assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary left


def test_read_json_or_none(tmp_path) -> None:
    p = tmp_path / "a.json"
    assert bio.read_json_or_none(p) is None  # missing
    p.write_text("{not json")
    assert bio.read_json_or_none(p) is None
    p.write_text('{"a": [1, 2]}')
    assert bio.read_json_or_none(p) == {"a": [1, 2]}
    assert bio.read_json_or_none(tmp_path) is None  # a folder


def test_lazy_getattr_resolves_on_first_use() -> None:
    from bulletdrive.lazy import lazy_getattr

    getter = lazy_getattr("bulletdrive", {"write_json": "io", "PathEstimate": "bulletdrive.types"})
    assert getter("write_json") is bio.write_json
    from bulletdrive.types import PathEstimate

    assert getter("PathEstimate") is PathEstimate
    with pytest.raises(AttributeError, match="module 'bulletdrive' has no attribute 'nope'"):
        getter("nope")
