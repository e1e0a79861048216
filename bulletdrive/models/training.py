"""Training a segmentation network as in the paper: eq.-1 weighted cross entropy, Adam, learning rate
``lr`` for the first 75% of the run then ``lr/10``, photometric + mirror augmentation, per-epoch (and
every ``val_every`` steps) validation at camera resolution, best and last checkpoints, a training curve.

Files written for ``out = runs/dsunet.safetensors``:
``runs/dsunet.safetensors`` (best validation F1; the last weights when there is no validation set),
``runs/dsunet.last.safetensors``, ``runs/dsunet.state.pt`` (optimizer etc. for ``resume``),
``runs/dsunet.curve.png`` and ``runs/dsunet.metrics.json`` (history and final figures)."""
from __future__ import annotations

import contextlib
import logging
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from tqdm import tqdm

from bulletdrive.errors import BadInput, WorkFailed
from bulletdrive.io import atomic_write_bytes, write_json
from bulletdrive.models.augment import AugmentConfig, augment_batch, augment_profile
from bulletdrive.models.checkpoint import load_checkpoint, save_checkpoint
from bulletdrive.models.evaluation import evaluate
from bulletdrive.models.frames import LaneFrames, SmallFrames, cache_small, open_lane_data, split_blocks
from bulletdrive.models.losses import prior_logit_offset, segmentation_loss
from bulletdrive.models.registry import create_model, model_info
from bulletdrive.models.segmenter import Segmenter
from bulletdrive.models.transform import InputTransform

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run (stored in the checkpoint's ``training`` metadata)."""

    model: str = "dsunet"
    epochs: int = 10
    batch: int = 4
    lr: float = 1e-4
    """Adam learning rate for the first ``lr_drop_at`` of the run."""
    lr_drop_at: float = 0.75
    """Fraction of the run (steps, or time under ``time_budget_s``) after which lr becomes lr*lr_factor."""
    lr_factor: float = 0.1
    input_hw: tuple[int, int] = (128, 256)
    crop_top: float = 0.40
    crop_bottom: float = 1.0
    max_steps: int | None = None
    """Stop after this many optimizer steps (the schedule then spans these steps)."""
    time_budget_s: float | None = None
    """Stop after this much training time [s]; the lr drop happens at lr_drop_at of it."""
    val_fraction: float = 0.1
    """Share of the data held out for validation when no validation folder is given."""
    max_val_frames: int = 120
    """Validation frames scored during training (evenly spread over the validation set)."""
    val_every: int | None = None
    """Also validate and checkpoint every this many steps (besides each epoch's end)."""
    checkpoint_every_s: float = 300.0
    """Write the last checkpoint and the resume state at least this often [s]."""
    augment: bool = True
    augment_profile: str = "basic"
    """Augmentation profile (``bulletdrive.models.augment.AUGMENT_PROFILES``: basic, transfer)."""
    precision: str = "auto"
    """"fp32", "bf16" (autocast) or "auto" (bf16 on CUDA and on CPUs with AMX/AVX512-BF16)."""
    device: str = "auto"
    seed: int = 0
    half_weights: bool = False
    """Store the checkpoints' weights as float16."""
    prior_correction: bool = True
    """Store logit_offset = log(N/P) of the training targets in the checkpoints, so that inference (and
    validation) report the calibrated probability instead of eq. 1's prior-shifted one
    (:func:`~bulletdrive.models.losses.prior_logit_offset`)."""
    model_kwargs: dict = field(default_factory=dict)
    accumulate: int = 1
    """Micro-batches per optimizer step in each process (gradient accumulation): ``batch`` is split into
    processes x accumulate micro-batches of equal size."""

    def transform(self) -> InputTransform:
        return InputTransform(crop_top=self.crop_top, crop_bottom=self.crop_bottom, height=self.input_hw[0],
                              width=self.input_hw[1])


def cpu_has_bf16() -> bool:
    """True if this CPU has bfloat16 units (``amx_bf16`` or ``avx512_bf16`` in /proc/cpuinfo): where bf16
    autocast (training, ``torch-bf16``) and OpenVINO's bf16 precision (the ``fast`` runtime) pay off; elsewhere
    bf16 is emulated and slower than float32."""
    try:
        flags = Path("/proc/cpuinfo").read_text().split("flags", 2)[1].split("\n", 1)[0].split()
    except (OSError, IndexError):
        return False
    return "amx_bf16" in flags or "avx512_bf16" in flags


def resolve_device(device: str) -> torch.device:
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        return torch.device(device)
    except RuntimeError:
        raise BadInput(f"--device: expected auto, cpu or cuda[:N], got {device!r}") from None


def use_bf16(precision: str, device: torch.device) -> bool:
    if precision not in ("auto", "fp32", "bf16"):
        raise BadInput(f"--precision: expected auto, fp32 or bf16, got {precision!r}")
    if precision == "auto":
        return device.type == "cuda" or cpu_has_bf16()
    return precision == "bf16"


def paths_for(out: Path) -> dict[str, Path]:
    stem = out.name[: -len(".safetensors")] if out.name.endswith(".safetensors") else out.stem
    d = out.parent
    return {"best": out, "last": d / f"{stem}.last.safetensors", "state": d / f"{stem}.state.pt",
            "curve": d / f"{stem}.curve.png", "metrics": d / f"{stem}.metrics.json"}


def _lr_at(cfg: TrainConfig, frac: float) -> float:
    return cfg.lr if frac < cfg.lr_drop_at else cfg.lr * cfg.lr_factor


def _spread(idx: Sequence[int], k: int) -> list[int]:
    idx = list(idx)
    if len(idx) <= k:
        return idx
    return [idx[int(j)] for j in np.linspace(0, len(idx) - 1, k).round().astype(int)]


def plot_curve(history: dict, path: Path, title: str) -> None:
    """Training loss per step (raw and smoothed) and validation F1 per evaluation, as a PNG."""
    import io

    from matplotlib.figure import Figure  # an Agg-rendered figure: no pyplot, no process-wide backend

    fig = Figure(figsize=(7, 4), dpi=100)
    ax = fig.subplots()
    steps, loss = np.asarray(history["step"]), np.asarray(history["loss"])
    if len(loss):
        ax.plot(steps, loss, color="0.8", lw=0.6, label="loss (step)")
        k = max(1, len(loss) // 25)
        smooth = np.convolve(loss, np.ones(k) / k, mode="valid")
        ax.plot(steps[k - 1:], smooth, color="C0", label=f"loss ({k}-step mean)")
    ax.set_xlabel("step")
    ax.set_ylabel("eq. 1 loss")
    if (loss > 0).any():  # a log axis needs a positive value (a run of zero-loss steps has none)
        ax.set_yscale("log")
    ax.set_title(title)
    if history["val"]:
        ax2 = ax.twinx()
        ax2.plot([v["step"] for v in history["val"]], [v["f1"] for v in history["val"]], "o-", color="C3",
                 label="val F1")
        ax2.set_ylabel("validation F1 (camera resolution)")
        ax2.set_ylim(0, 1)
        ax2.legend(loc="lower right")
    ax.legend(loc="upper right")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    atomic_write_bytes(path, buf.getvalue())


@dataclass
class _Dist:
    """Where this process stands in a (possibly distributed) run: ``world`` processes, this one ``rank``."""

    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def on(self) -> bool:
        return self.world > 1

    @property
    def main(self) -> bool:
        return self.rank == 0

    @staticmethod
    def from_env() -> "_Dist":
        """RANK / WORLD_SIZE / LOCAL_RANK as torchrun (and ``train --nproc``) set them."""
        try:
            world = int(os.environ.get("WORLD_SIZE", "1"))
            rank = int(os.environ.get("RANK", "0"))
            local = int(os.environ.get("LOCAL_RANK", str(rank)))
        except ValueError:
            raise BadInput("WORLD_SIZE / RANK / LOCAL_RANK: expected integers (as torchrun sets them)") from None
        return _Dist(rank, world, local)

    def init(self, device: torch.device) -> None:
        """Join the process group (NCCL on CUDA, gloo on CPU) unless already in one."""
        import torch.distributed as dist

        if self.on and not dist.is_initialized():
            dist.init_process_group("nccl" if device.type == "cuda" else "gloo")

    def mean(self, value: float) -> float:
        """The mean of ``value`` over the processes."""
        if not self.on:
            return value
        import torch.distributed as dist

        t = torch.tensor([value], dtype=torch.float64)
        dist.all_reduce(t)
        return float(t.item()) / self.world

    def from_main(self, value: float) -> float:
        """Rank 0's ``value`` on every process (so that every process takes the same decisions)."""
        if not self.on:
            return value
        import torch.distributed as dist

        t = torch.tensor([value], dtype=torch.float64)
        dist.broadcast(t, 0)
        return float(t.item())


class _Indices(torch.utils.data.Dataset):
    """The frame indices 0..n-1 as a dataset, for :class:`torch.utils.data.DistributedSampler`."""

    def __init__(self, n: int) -> None:
        self.n = n

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> int:
        return i


def micro_batches(n: int, batch: int, replicas: int, replica: int, epoch: int, seed: int) -> list[np.ndarray]:
    """The micro-batches (sorted frame indices) of ``replica`` in ``epoch``: the epoch's shuffled order
    (:class:`~torch.utils.data.DistributedSampler`, seeded ``seed + epoch``) split over ``replicas``,
    ``batch // replicas`` frames per optimizer step each. Every replica gets the same number of steps
    (the sampler pads the order), so distributed processes stay in step."""
    from torch.utils.data import DistributedSampler

    sampler = DistributedSampler(_Indices(n), num_replicas=replicas, rank=replica, shuffle=True, seed=seed)
    sampler.set_epoch(epoch)
    own = np.fromiter(iter(sampler), dtype=np.int64)
    micro = batch // replicas
    return [np.sort(own[i:i + micro]) for i in range(0, len(own), micro)]


def augment_frames(images: np.ndarray, targets: np.ndarray, idx: np.ndarray, seed: int, epoch: int,
                   cfg: AugmentConfig = AugmentConfig()) -> tuple[np.ndarray, np.ndarray]:
    """Augment each frame with its own generator seeded by (seed, epoch, frame index): the same draw
    whichever process or micro-batch the frame lands in."""
    out_i, out_t = np.empty_like(images), np.empty_like(targets)
    for j, i in enumerate(idx):
        rng = np.random.default_rng([int(seed), int(epoch), int(i)])
        out_i[j:j + 1], out_t[j:j + 1] = augment_batch(images[j:j + 1], targets[j:j + 1], rng, cfg)
    return out_i, out_t


@dataclass
class _Run:
    """The state of one training run, shared by the steps below."""

    cfg: TrainConfig
    dist: _Dist
    model: torch.nn.Module
    """The network itself (the DistributedDataParallel wrapper, if any, is ``net``)."""
    net: torch.nn.Module
    opt: torch.optim.Optimizer
    device: torch.device
    bf16: bool
    transform: InputTransform
    output: str
    paths: dict[str, Path]
    frames: SmallFrames
    val_list: list
    total_steps: int
    steps_per_epoch: int
    base_meta: dict
    data_info: dict
    step: int = 0
    epoch: int = 0
    elapsed: float = 0.0
    history: dict = field(default_factory=lambda: {"step": [], "loss": [], "lr": [], "val": []})
    best: dict = field(default_factory=lambda: {"f1": -1.0})

    @property
    def n(self) -> int:
        return len(self.frames)


def _torch_threads_restored(fn):
    """Run ``fn`` and put torch's intra-op thread count back afterwards (``train`` sets it from its
    ``threads`` argument): a library call leaves no process-wide change behind."""
    import functools

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        before = torch.get_num_threads()
        try:
            return fn(*args, **kwargs)
        finally:
            torch.set_num_threads(before)

    return wrapper


@_torch_threads_restored
def train(cfg: TrainConfig, train_sources: Sequence[tuple[LaneFrames, Sequence[int], str]],
          val_sources: Sequence[tuple[LaneFrames, Sequence[int], str]], out: str | Path,
          resume: bool = False, init: str | Path | None = None, threads: int | None = None,
          progress: bool = True, data_info: dict | None = None) -> dict:
    """Train ``cfg.model`` on the given frames and write the checkpoints of the module docstring.

    Under torchrun (``WORLD_SIZE`` > 1 in the environment) every process trains on its share of each batch
    (DistributedDataParallel: gradients averaged, so a step equals one single-process step with gradient
    accumulation over the same micro-batches); rank 0 validates and writes the files.

    Returns the final summary (also in ``<stem>.metrics.json``): ``model``, ``steps``, ``epochs``,
    ``best`` (validation figures of the best checkpoint), ``last_val``, ``seconds``, ``history``."""
    out = Path(out)
    _check_config(cfg, out)
    dist = _Dist.from_env()
    if cfg.batch % (dist.world * cfg.accumulate):
        raise BadInput(f"--batch {cfg.batch}: must be a multiple of processes x --accumulate "
                       f"({dist.world} x {cfg.accumulate})")
    device = resolve_device(cfg.device)
    if device.type == "cuda" and dist.on:
        device = torch.device("cuda", dist.local_rank)
    local_world = int(os.environ.get("LOCAL_WORLD_SIZE", dist.world)) if dist.on else 1
    torch.set_num_threads(threads or max(1, (os.cpu_count() or 1) // max(1, local_world)))
    torch.manual_seed(cfg.seed)
    dist.init(device)
    run = _setup(cfg, dist, device, train_sources, val_sources, out, resume, init, progress, data_info or {})
    bar = tqdm(total=run.total_steps, initial=run.step, desc=f"train {cfg.model}", unit="step",
               disable=not (progress and dist.main))
    last_val = run.history["val"][-1] if run.history["val"] else None
    try:
        last_val = _train_loop(run, bar, last_val)
        if not run.history["val"] or run.history["val"][-1]["step"] != run.step:
            last_val = _validate(run)
            if last_val:
                run.history["val"].append(last_val)
            _save_all(run, last_val)
    finally:
        bar.close()
    summary = {"model": cfg.model, "out": str(out), "steps": run.step, "epochs": run.epoch, "frames": run.n,
               "val_frames": sum(len(i) for _, i, _ in run.val_list),
               "best": run.best if run.best["f1"] >= 0 else None, "last_val": last_val,
               "seconds": run.elapsed, "bf16": run.bf16, "device": str(device), "processes": dist.world,
               "history": run.history}
    if dist.main:
        write_json(run.paths["metrics"], summary)
    return summary


def _check_config(cfg: TrainConfig, out: Path) -> None:
    model_info(cfg.model)
    if out.exists() and out.is_dir():
        raise BadInput(f"--out {out}: expected a checkpoint file name (e.g. runs/{cfg.model}.safetensors)")
    if cfg.epochs <= 0 or cfg.batch <= 0 or cfg.lr <= 0:
        raise BadInput("--epochs, --batch and --lr must be positive")
    if cfg.max_steps is not None and cfg.max_steps <= 0:
        raise BadInput(f"--max-steps: expected a positive count, got {cfg.max_steps}")
    if cfg.accumulate < 1:
        raise BadInput(f"--accumulate: expected a positive count, got {cfg.accumulate}")


def _load_state(path: Path, model: str) -> dict:
    if not path.is_file():
        raise BadInput(f"--resume: no training state at {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        raise BadInput(f"{path}: corrupt training state ({' '.join(str(e).split())[:150]})") from None
    if not isinstance(state, dict):
        raise BadInput(f"{path}: training state is a {type(state).__name__}, expected a dict")
    if state.get("model") != model:
        raise BadInput(f"{path}: training state is for model {state.get('model')!r}, not {model!r}")
    for key, tp in _STATE_KEYS.items():
        if not isinstance(state.get(key), tp) or isinstance(state.get(key), bool):
            raise BadInput(f"{path}: training state field {key!r} is missing or of the wrong type")
    return state


_STATE_KEYS = {"model": str, "weights": dict, "optimizer": dict, "step": int, "epoch": int,
               "elapsed_s": (int, float), "history": dict, "best": dict, "torch_rng": torch.Tensor}
"""The fields of a ``.state.pt`` and their types (checked before any is used)."""


def _setup(cfg: TrainConfig, dist: _Dist, device: torch.device, train_sources, val_sources, out: Path,
           resume: bool, init: str | Path | None, progress: bool, data_info: dict) -> _Run:
    """Model (from the resume state, ``init`` or fresh), optimizer, cached frames and the schedule."""
    info = model_info(cfg.model)
    paths = paths_for(out)
    model = create_model(cfg.model, **cfg.model_kwargs)
    state = _load_state(paths["state"], cfg.model) if resume else None
    if state is not None:
        try:
            model.load_state_dict(state["weights"])
        except (RuntimeError, TypeError, KeyError, AttributeError) as e:
            raise BadInput(f"{paths['state']}: training state weights do not fit {cfg.model!r} "
                           f"({' '.join(str(e).split())[:150]})") from None
        if not all(bool(torch.isfinite(t).all()) for t in model.state_dict().values() if t.is_floating_point()):
            raise BadInput(f"{paths['state']}: training state weights hold NaN or inf")
    elif init is not None:
        init_model, _ = load_checkpoint(init, architecture=cfg.model)
        model.load_state_dict(init_model.state_dict())
    model.to(device)
    if device.type == "cpu":
        model = model.to(memory_format=torch.channels_last)
    net = model
    if dist.on:
        from torch.nn.parallel import DistributedDataParallel

        net = DistributedDataParallel(model, device_ids=[device.index] if device.type == "cuda" else None)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    transform = cfg.transform()
    frames: SmallFrames = cache_small(train_sources, transform, progress and dist.main)
    n = len(frames)
    if n == 0:
        raise BadInput("--data: no training frames")
    steps_per_epoch = len(micro_batches(n, cfg.batch, dist.world * cfg.accumulate, 0, 0, cfg.seed))
    total_steps = cfg.epochs * steps_per_epoch
    if cfg.max_steps is not None:
        total_steps = min(total_steps, cfg.max_steps)
    pos_frac = float(frames.targets.mean())
    base_meta = {"architecture": cfg.model, "kwargs": dict(cfg.model_kwargs), "transform": transform.to_dict(),
                 "logit_offset": prior_logit_offset(pos_frac) if cfg.prior_correction else 0.0,
                 "train_positive_fraction": pos_frac}
    val_list = [(ds, _spread(idx, cfg.max_val_frames), name) for ds, idx, name in val_sources if len(idx)]
    run = _Run(cfg=cfg, dist=dist, model=model, net=net, opt=opt, device=device,
               bf16=use_bf16(cfg.precision, device), transform=transform, output=info.output, paths=paths,
               frames=frames, val_list=val_list, total_steps=total_steps, steps_per_epoch=steps_per_epoch,
               base_meta=base_meta, data_info=data_info)
    if state is not None:
        try:
            opt.load_state_dict(state["optimizer"])
            run.step, run.epoch, run.elapsed = int(state["step"]), int(state["epoch"]), float(state["elapsed_s"])
            run.history, run.best = state["history"], state["best"]
            torch.set_rng_state(state["torch_rng"])
        except (KeyError, TypeError, ValueError, RuntimeError) as e:
            raise BadInput(f"{paths['state']}: training state does not fit this run "
                           f"({type(e).__name__}: {' '.join(str(e).split())[:150]})") from None
    return run


def _training_meta(run: _Run) -> dict:
    d = asdict(run.cfg)
    d.update(steps=run.step, epochs_done=run.epoch, frames=run.n, train_seconds=round(run.elapsed, 1),
             device=str(run.device), bf16=run.bf16, threads=torch.get_num_threads(), processes=run.dist.world,
             data=run.data_info)
    return d


def _validate(run: _Run) -> dict | None:
    """Validation figures at camera resolution (rank 0 only; None elsewhere or without validation data)."""
    if not run.val_list or not run.dist.main:
        return None
    was = run.model.training
    run.model.eval()
    seg = Segmenter(run.model, {**run.base_meta, "output": run.output},
                    runtime="torch-bf16" if run.bf16 else "torch")
    counts = evaluate(seg, run.val_list, progress=False)
    run.model.train(was)
    rec = {k: v for k, v in counts.as_dict().items() if k in ("frames", "accuracy", "precision", "recall", "f1")}
    rec.update(step=run.step, epoch=run.epoch)
    return rec


def _save_all(run: _Run, val: dict | None) -> None:
    """The last (and, when ``val`` is the best so far, the best) checkpoint, the resume state and the curve;
    written by rank 0 only."""
    if not run.dist.main:
        return
    cfg, model, paths, best = run.cfg, run.model, run.paths, run.best
    meta = {**run.base_meta, "training": _training_meta(run), "metrics": {"val": val, "best_val": best}}
    save_checkpoint(paths["last"], model, meta, half=cfg.half_weights)
    if val is not None and val["f1"] > best["f1"]:
        best.clear()
        best.update(val)
        meta["metrics"]["best_val"] = dict(best)
        save_checkpoint(paths["best"], model, meta, half=cfg.half_weights)
    elif not run.val_list:
        save_checkpoint(paths["best"], model, meta, half=cfg.half_weights)
    st = {"model": cfg.model, "weights": model.state_dict(), "optimizer": run.opt.state_dict(), "step": run.step,
          "epoch": run.epoch, "elapsed_s": run.elapsed, "history": run.history, "best": dict(best),
          "torch_rng": torch.get_rng_state()}
    import io

    buf = io.BytesIO()
    torch.save(st, buf)
    atomic_write_bytes(paths["state"], buf.getvalue())
    plot_curve(run.history, paths["curve"], f"{cfg.model}: {run.n} frames, batch {cfg.batch}")


def _done(run: _Run) -> bool:
    if run.step >= run.total_steps:
        return True
    return run.cfg.time_budget_s is not None and run.elapsed >= run.cfg.time_budget_s


def _fraction(run: _Run) -> float:
    """How far the run is [0-1] (steps, or time under a time budget), for the learning-rate schedule."""
    cfg = run.cfg
    if cfg.time_budget_s is not None:
        by_time = run.elapsed / cfg.time_budget_s
        return max(run.step / max(run.total_steps, 1), by_time) if cfg.max_steps else by_time
    return run.step / max(run.total_steps, 1)


def _train_step(run: _Run, batches: list[np.ndarray]) -> tuple[float, float]:
    """One optimizer step over this process's ``batches`` (accumulated; DDP averages over the processes);
    returns (mean loss over every process's micro-batches, lr)."""
    cfg, device = run.cfg, run.device
    lr = _lr_at(cfg, _fraction(run))
    for g in run.opt.param_groups:
        g["lr"] = lr
    run.opt.zero_grad(set_to_none=True)
    total = 0.0
    for k, idx in enumerate(batches):
        # dropout draws from a generator seeded per (step, micro-batch), so the same micro-batch gets the same
        # masks whichever process runs it
        replica = run.dist.rank * cfg.accumulate + k
        torch.manual_seed(int(np.random.SeedSequence([cfg.seed, run.step, replica]).generate_state(1)[0]))
        imgs, tgts = run.frames.images[idx], run.frames.targets[idx]
        if cfg.augment:
            imgs, tgts = augment_frames(imgs, tgts, idx, cfg.seed, run.epoch, augment_profile(cfg.augment_profile))
        x = torch.from_numpy(np.stack([run.transform.normalise(im) for im in imgs])).to(device)
        y = torch.from_numpy(tgts.astype(np.float32)).to(device)
        if device.type == "cpu":
            x = x.contiguous(memory_format=torch.channels_last)
        sync = contextlib.nullcontext() if k == len(batches) - 1 or not run.dist.on else run.net.no_sync()
        with sync:
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=run.bf16):
                logits = run.net(x)
            loss = segmentation_loss(run.output, logits.float(), y) / len(batches)
            loss.backward()
        total += loss.item()
    run.opt.step()
    return run.dist.mean(total), lr


def _train_loop(run: _Run, bar: Any, last_val: dict | None) -> dict | None:
    """Epochs of steps until the step count or the time budget is reached, validating and checkpointing per
    epoch (and every ``val_every`` steps or ``checkpoint_every_s``). A resumed run continues inside its epoch
    where it stopped (the epoch's order is fixed by the seed)."""
    cfg, dist = run.cfg, run.dist
    last_save = time.monotonic()
    while not _done(run):
        per_replica = [micro_batches(run.n, cfg.batch, dist.world * cfg.accumulate, dist.rank * cfg.accumulate + j,
                                     run.epoch, cfg.seed) for j in range(cfg.accumulate)]
        start = run.step - run.epoch * run.steps_per_epoch
        for s in range(max(0, start), run.steps_per_epoch):
            if _done(run):
                break
            t0 = time.perf_counter()
            loss_v, lr = _train_step(run, [b[s] for b in per_replica])
            run.step += 1
            run.elapsed = dist.from_main(run.elapsed + time.perf_counter() - t0)
            run.history["step"].append(run.step)
            run.history["loss"].append(loss_v)
            run.history["lr"].append(lr)
            bar.update()
            bar.set_postfix(loss=f"{loss_v:.4f}", lr=f"{lr:.0e}", f1=f"{last_val['f1']:.3f}" if last_val else "-")
            if cfg.val_every and run.step % cfg.val_every == 0:
                last_val = _validate(run)
                if last_val:
                    run.history["val"].append(last_val)
                    log.info("step %d (%.0f s, lr %.0e, loss %.4f): val F1 %.4f precision %.4f recall %.4f",
                             run.step, run.elapsed, lr, float(np.mean(run.history["loss"][-50:])),
                             last_val["f1"], last_val["precision"], last_val["recall"])
                _save_all(run, last_val)
                last_save = time.monotonic()
            elif dist.from_main(float(time.monotonic() - last_save > cfg.checkpoint_every_s)):
                _save_all(run, None)
                last_save = time.monotonic()
        else:
            run.epoch += 1
            last_val = _validate(run)
            if last_val:
                run.history["val"].append(last_val)
                log.info("epoch %d step %d: val F1 %.4f precision %.4f recall %.4f", run.epoch, run.step,
                         last_val["f1"], last_val["precision"], last_val["recall"])
            _save_all(run, last_val)
            last_save = time.monotonic()
    return last_val


def run_train(model: str = "dsunet", data: str | Path | Sequence[str | Path] = (),
              val: str | Path | Sequence[str | Path] | None = None, out: str | Path = "runs/model.safetensors",
              epochs: int = 10, batch: int = 4, lr: float = 1e-4, input_hw: tuple[int, int] = (128, 256),
              max_steps: int | None = None, time_budget_s: float | None = None, resume: bool = False,
              init: str | Path | None = None, val_every: int | None = None, max_val_frames: int = 120,
              crop_top: float = 0.40, precision: str = "auto", device: str = "auto", seed: int = 0,
              half_weights: bool = False, threads: int | None = None, augment: bool = True,
              max_frames: int | None = None, prior_correction: bool = True, progress: bool = True,
              accumulate: int = 1, nproc: int = 1, augment_profile: str = "basic") -> dict:
    """``bulletdrive train``: open the dataset folders (bulletdrive or TuSimple format), hold out
    validation frames (``val`` folders, else 10% of the data in blocks) and :func:`train`.

    ``nproc`` > 1 trains with DistributedDataParallel on that many local processes (as ``torchrun
    --nproc-per-node N -m bulletdrive train ...`` does on one machine): ``batch`` is the batch of one
    optimizer step over all processes; ``accumulate`` splits each process's share further into micro-batches
    (gradient accumulation)."""
    kwargs = {k: v for k, v in locals().items() if k != "nproc"}
    if isinstance(nproc, bool) or not isinstance(nproc, int) or nproc < 1:
        raise BadInput(f"--nproc: expected a positive number of processes, got {nproc}")
    cfg, train_sources, val_sources, data_info = _prepare(kwargs)
    if nproc > 1:
        if _Dist.from_env().on:
            raise BadInput("--nproc: this process already is one of a torchrun group; drop --nproc")
        _check_config(cfg, Path(out))
        if cfg.batch % (nproc * cfg.accumulate):
            raise BadInput(f"--batch {cfg.batch}: must be a multiple of --nproc x --accumulate "
                           f"({nproc} x {cfg.accumulate})")
        return launch_processes(nproc, kwargs)
    return train(cfg, train_sources, val_sources, out, resume=resume, init=init, threads=threads,
                 progress=progress, data_info=data_info)


def _prepare(kw: dict) -> tuple[TrainConfig, list, list, dict]:
    """The TrainConfig of :func:`run_train`'s arguments and its training / validation sources."""
    model_info(kw["model"])
    data, val = kw["data"], kw["val"]
    dirs = [data] if isinstance(data, (str, Path)) else list(data)
    if not dirs:
        raise BadInput("--data: at least one dataset folder is needed")
    vdirs = [] if val is None else ([val] if isinstance(val, (str, Path)) else list(val))
    cfg = TrainConfig(model=kw["model"], epochs=kw["epochs"], batch=kw["batch"], lr=kw["lr"],
                      input_hw=tuple(kw["input_hw"]), crop_top=kw["crop_top"], max_steps=kw["max_steps"],
                      time_budget_s=kw["time_budget_s"], max_val_frames=kw["max_val_frames"],
                      val_every=kw["val_every"], augment=kw["augment"], precision=kw["precision"],
                      device=kw["device"], seed=kw["seed"], half_weights=kw["half_weights"],
                      prior_correction=kw["prior_correction"], accumulate=kw["accumulate"],
                      augment_profile=kw.get("augment_profile", "basic"))
    cfg.transform()  # validates the input size and crop
    augment_profile(cfg.augment_profile)  # BadInput for an unknown profile
    max_frames = kw["max_frames"]
    train_sources, val_sources = [], []
    for d in dirs:
        ds = open_lane_data(d)
        n = len(ds) if max_frames is None else min(len(ds), max_frames)
        if vdirs:
            train_sources.append((ds, range(n), str(d)))
        else:
            tr, va = split_blocks(n, cfg.val_fraction)
            train_sources.append((ds, tr, str(d)))
            if va:
                val_sources.append((ds, va, str(d)))
    for d in vdirs:
        ds = open_lane_data(d)
        val_sources.append((ds, range(len(ds)), str(d)))
    data_info = {"train": [str(d) for d in dirs], "val": [str(d) for d in vdirs] or "held-out blocks",
                 "train_frames": sum(len(i) for _, i, _ in train_sources),
                 "val_frames": sum(len(i) for _, i, _ in val_sources)}
    return cfg, train_sources, val_sources, data_info


def launch_processes(nproc: int, kwargs: dict) -> dict:
    """Run :func:`run_train` with ``kwargs`` on ``nproc`` local processes (one process group over
    127.0.0.1, torch's ``start_processes``); returns rank 0's summary. The processes die with this one; a
    failure in any of them stops all (BadInput / WorkFailed keep their one-line message)."""
    import json
    import multiprocessing as mp
    import socket

    import torch.multiprocessing as tmp

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    errors = mp.get_context("spawn").SimpleQueue()
    try:
        tmp.start_processes(_process_main, args=(nproc, port, kwargs, errors), nprocs=nproc, join=True,
                            start_method="spawn")
    except (tmp.ProcessRaisedException, tmp.ProcessExitedException) as e:
        kind, msg = errors.get() if not errors.empty() else ("", f"a training process failed: "
                                                                 f"{' '.join(str(e).split())[:200]}")
        raise (BadInput if kind == "BadInput" else WorkFailed)(msg) from None
    return json.loads(paths_for(Path(kwargs["out"]))["metrics"].read_text())


def _process_main(local_rank: int, world: int, port: int, kwargs: dict, errors: Any) -> None:
    from bulletdrive.concurrency import die_with_parent

    die_with_parent()
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), WORLD_SIZE=str(world),
                      RANK=str(local_rank), LOCAL_RANK=str(local_rank), LOCAL_WORLD_SIZE=str(world))
    try:
        run_train(**{**kwargs, "progress": kwargs["progress"] and local_rank == 0})
    except (BadInput, WorkFailed) as e:
        errors.put((type(e).__name__, str(e)))
        raise SystemExit(2) from None
    finally:
        import torch.distributed as dist

        if dist.is_initialized():
            dist.destroy_process_group()
