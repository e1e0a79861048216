"""DDP training: 2 processes (gloo, 1 thread each) take the same 3 steps as one process accumulating the
gradients of the same 2 micro-batches; rank 0 writes one checkpoint that loads wherever a checkpoint loads;
``--resume`` on 2 processes continues exactly as the single process does; bad process counts are one-line
errors."""
from __future__ import annotations


import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from bulletdrive.cli import main
from bulletdrive.errors import BadInput
from bulletdrive.models.checkpoint import load_checkpoint, read_metadata
from bulletdrive.models.registry import create_model
from bulletdrive.models.segmenter import load_segmenter
from bulletdrive.models.training import micro_batches, run_train

COMMON = dict(model="dsunet", input_hw=(16, 32), batch=4, lr=1e-3, epochs=1, max_steps=3, precision="fp32",
              threads=1, progress=False, max_val_frames=2, seed=3, augment=True)


@pytest.fixture(scope="module")
def ddp_and_single(tiny_dataset, tmp_path_factory):
    root = tmp_path_factory.mktemp("ddp")
    single = run_train(data=tiny_dataset, out=root / "one" / "m.safetensors", accumulate=2, **COMMON)
    ddp = run_train(data=tiny_dataset, out=root / "two" / "m.safetensors", nproc=2, **COMMON)
    return root, single, ddp


@pytest.mark.slow
def test_two_processes_equal_one_process_with_accumulation(ddp_and_single) -> None:
    root, single, ddp = ddp_and_single
    assert single["steps"] == ddp["steps"] == 3 and ddp["processes"] == 2 and single["processes"] == 1
    a = load_file(root / "one" / "m.last.safetensors")
    b = load_file(root / "two" / "m.last.safetensors")
    names = [n for n, _ in create_model("dsunet").named_parameters()]
    assert names and set(names) <= set(a) and set(names) <= set(b)
    init = create_model("dsunet").state_dict()
    moved = 0
    for n in names:
        ref = a[n].double()
        assert torch.linalg.norm(b[n].double() - ref) <= 1e-5 * torch.linalg.norm(ref), n
        moved += not torch.equal(a[n], init[n])
    assert moved > len(names) // 2  # the 3 steps changed the weights (a real comparison)
    np.testing.assert_allclose(ddp["history"]["loss"], single["history"]["loss"], rtol=1e-5)
    # rank 0 alone wrote: the same file set as the single process, no per-rank copies
    assert sorted(p.name for p in (root / "two").iterdir()) == sorted(p.name for p in (root / "one").iterdir())


@pytest.mark.slow
def test_ddp_checkpoint_loads_and_resumes(ddp_and_single, tiny_dataset, tmp_path) -> None:
    root, _, _ = ddp_and_single
    ckpt = root / "two" / "m.safetensors"
    model, meta = load_checkpoint(ckpt, architecture="dsunet")
    assert meta["training"]["processes"] == 2 and meta["training"]["steps"] == 3
    assert not any(k.startswith("module.") for k in model.state_dict())
    seg = load_segmenter(str(ckpt), "torch")
    prob = seg.predict(np.zeros((96, 128, 3), np.uint8))
    assert prob.shape == (96, 128) and np.isfinite(prob).all()
    assert read_metadata(ckpt)["architecture"] == "dsunet"
    # --resume: 2 processes continue from rank 0's state exactly as one process continues from its own
    runs = {}
    for name, extra in (("one", {"accumulate": 2}), ("two", {"nproc": 2})):
        (tmp_path / name).mkdir()
        for f in (root / name).iterdir():
            (tmp_path / name / f.name).write_bytes(f.read_bytes())
        runs[name] = run_train(data=tiny_dataset, out=tmp_path / name / "m.safetensors", resume=True,
                               **{**COMMON, "max_steps": 5}, **extra)
        assert runs[name]["steps"] == 5 and len(runs[name]["history"]["loss"]) == 5
    np.testing.assert_allclose(runs["two"]["history"]["loss"], runs["one"]["history"]["loss"], rtol=1e-5)
    a = load_file(tmp_path / "one" / "m.last.safetensors")
    b = load_file(tmp_path / "two" / "m.last.safetensors")
    for n, _ in create_model("dsunet").named_parameters():
        assert torch.linalg.norm(b[n].double() - a[n].double()) <= 1e-5 * torch.linalg.norm(a[n].double()), n


def test_micro_batches_split_each_step_over_the_replicas() -> None:
    n, batch = 10, 4
    one = micro_batches(n, batch, 1, 0, epoch=2, seed=5)
    two = [micro_batches(n, batch, 2, r, epoch=2, seed=5) for r in range(2)]
    assert len(two[0]) == len(two[1]) == 3  # padded: every replica takes as many steps
    # a step's batch does not depend on the process count: the replicas' micro-batches make the same step
    for s in range(3):
        assert sorted(two[0][s].tolist() + two[1][s].tolist()) == sorted(one[s].tolist())
    assert set(np.concatenate(two[0] + two[1]).tolist()) == set(range(n))
    assert set(np.concatenate(one).tolist()) == set(range(n)) and all(len(b) <= batch for b in one)
    assert all(np.all(np.diff(b) > 0) for b in two[0] + two[1])
    assert not np.array_equal(np.concatenate(one), np.concatenate(micro_batches(n, batch, 1, 0, 3, 5)))


@pytest.mark.parametrize("argv, message", [
    (["--nproc", "0"], "--nproc: expected a positive number"),
    (["--nproc", "3"], "--batch 4: must be a multiple of --nproc x --accumulate (3 x 1)"),
    (["--accumulate", "0"], "--accumulate: expected a positive count"),
])
def test_bad_process_counts_exit_2(argv, message, tiny_dataset, tmp_path, capsys) -> None:
    rc = main(["train", "--data", str(tiny_dataset), "--out", str(tmp_path / "m.safetensors"), "--input",
               "16x32", "--batch", "4", "--quiet", *argv])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and message in err and len(err.splitlines()) == 1
    assert not any(tmp_path.iterdir())


def test_library_refuses_nproc_inside_a_torchrun_group(tiny_dataset, tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("WORLD_SIZE", "2")
    with pytest.raises(BadInput, match="already is one of a torchrun group"):
        run_train(data=tiny_dataset, out=tmp_path / "m.safetensors", nproc=2, **COMMON)
