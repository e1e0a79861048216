"""``collect --backend ray``: the work units as Ray tasks (on a local 2-CPU Ray) that return their files,
written by the driver: byte-identical to the local runs (``workers`` 1 and 2 give the same bytes, see
test_data_collect); a bad backend or address is one line, exit 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bulletdrive.cli import main
from tests.data.conftest import collect_small
from tests.data.test_data_collect import _tree


@pytest.mark.slow
def test_ray_backend_is_byte_identical_to_local(ray_local, small_dataset: Path, tmp_path: Path) -> None:
    out = collect_small(tmp_path / "ray", backend="ray")
    assert _tree(out) == _tree(small_dataset)
    info = json.loads((out / ".collect" / "last_run.json").read_text())
    assert info["backend"] == "ray" and info["produced"] == 8


def test_address_without_the_ray_backend_exits_2(tmp_path: Path, capsys) -> None:
    out = tmp_path / "ds"
    rc = main(["collect", "--tracks", "train-1", "--frames", "2", "--out", str(out), "--quiet", "--address",
               "127.0.0.1:1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and err == ["bulletdrive collect: error: --address: only with --backend ray"]
    assert not out.exists()
