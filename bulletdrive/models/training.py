"""Training a segmentation network as in the paper: eq.-1 weighted cross entropy, Adam, learning rate
``lr`` for the first 75% of the run then ``lr/10``, photometric + mirror augmentation, per-epoch (and
every ``val_every`` steps) validation at camera resolution, best and last checkpoints, a training curve.

Files written for ``out = runs/dsunet.safetensors``:
``runs/dsunet.safetensors`` (best validation F1; the last weights when there is no validation set),
``runs/dsunet.last.safetensors``, ``runs/dsunet.state.pt`` (optimizer etc. for ``resume``),
``runs/dsunet.curve.png`` and ``runs/dsunet.metrics.json`` (history and final figures)."""
from __future__ import annotations

import logging
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from tqdm import tqdm

from bulletdrive.errors import BadInput
from bulletdrive.io import atomic_write_bytes, write_json
from bulletdrive.models.augment import augment_batch, augment_profile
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

    def transform(self) -> InputTransform:
        return InputTransform(crop_top=self.crop_top, crop_bottom=self.crop_bottom, height=self.input_hw[0],
                              width=self.input_hw[1])


def _cpu_has_bf16() -> bool:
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
        return device.type == "cuda" or _cpu_has_bf16()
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

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4), dpi=100)
    steps, loss = np.asarray(history["step"]), np.asarray(history["loss"])
    if len(loss):
        ax.plot(steps, loss, color="0.8", lw=0.6, label="loss (step)")
        k = max(1, len(loss) // 25)
        smooth = np.convolve(loss, np.ones(k) / k, mode="valid")
        ax.plot(steps[k - 1:], smooth, color="C0", label=f"loss ({k}-step mean)")
    ax.set_xlabel("step")
    ax.set_ylabel("eq. 1 loss")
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
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def train(cfg: TrainConfig, train_sources: Sequence[tuple[LaneFrames, Sequence[int], str]],
          val_sources: Sequence[tuple[LaneFrames, Sequence[int], str]], out: str | Path,
          resume: bool = False, init: str | Path | None = None, threads: int | None = None,
          progress: bool = True, data_info: dict | None = None) -> dict:
    """Train ``cfg.model`` on the given frames and write the checkpoints of the module docstring.

    Returns the final summary (also in ``<stem>.metrics.json``): ``model``, ``steps``, ``epochs``,
    ``best`` (validation figures of the best checkpoint), ``last_val``, ``seconds``, ``history``."""
    info = model_info(cfg.model)
    out = Path(out)
    paths = paths_for(out)
    if out.exists() and out.is_dir():
        raise BadInput(f"--out {out}: expected a checkpoint file name (e.g. runs/{cfg.model}.safetensors)")
    if cfg.epochs <= 0 or cfg.batch <= 0 or cfg.lr <= 0:
        raise BadInput("--epochs, --batch and --lr must be positive")
    if cfg.max_steps is not None and cfg.max_steps <= 0:
        raise BadInput(f"--max-steps: expected a positive count, got {cfg.max_steps}")
    transform = cfg.transform()
    device = resolve_device(cfg.device)
    bf16 = use_bf16(cfg.precision, device)
    torch.set_num_threads(threads or os.cpu_count() or 1)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)

    model = create_model(cfg.model, **cfg.model_kwargs)
    state = None
    if resume:
        if not paths["state"].is_file():
            raise BadInput(f"--resume: no training state at {paths['state']}")
        try:
            state = torch.load(paths["state"], map_location="cpu", weights_only=True)
        except Exception as e:
            raise BadInput(f"{paths['state']}: corrupt training state ({' '.join(str(e).split())[:150]})") \
                from None
        if state.get("model") != cfg.model:
            raise BadInput(f"{paths['state']}: training state is for model {state.get('model')!r}, "
                           f"not {cfg.model!r}")
        model.load_state_dict(state["weights"])
    elif init is not None:
        init_model, _ = load_checkpoint(init, architecture=cfg.model)
        model.load_state_dict(init_model.state_dict())
    model.to(device)
    if device.type == "cpu":
        model = model.to(memory_format=torch.channels_last)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)

    train_frames: SmallFrames = cache_small(train_sources, transform, progress)
    n = len(train_frames)
    if n == 0:
        raise BadInput("--data: no training frames")
    val_list = [(ds, _spread(idx, cfg.max_val_frames), name) for ds, idx, name in val_sources if len(idx)]
    steps_per_epoch = math.ceil(n / cfg.batch)
    total_steps = cfg.epochs * steps_per_epoch
    if cfg.max_steps is not None:
        total_steps = min(total_steps, cfg.max_steps)

    step, epoch, elapsed = 0, 0, 0.0
    history: dict = {"step": [], "loss": [], "lr": [], "val": []}
    best = {"f1": -1.0}
    if state is not None:
        opt.load_state_dict(state["optimizer"])
        step, epoch, elapsed = int(state["step"]), int(state["epoch"]), float(state["elapsed_s"])
        history, best = state["history"], state["best"]
        rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])

    pos_frac = float(train_frames.targets.mean())
    base_meta = {"architecture": cfg.model, "kwargs": dict(cfg.model_kwargs), "transform": transform.to_dict(),
                 "logit_offset": prior_logit_offset(pos_frac) if cfg.prior_correction else 0.0,
                 "train_positive_fraction": pos_frac}

    def training_meta() -> dict:
        d = asdict(cfg)
        d.update(steps=step, epochs_done=epoch, frames=n, train_seconds=round(elapsed, 1),
                 device=str(device), bf16=bf16, threads=torch.get_num_threads(), data=data_info or {})
        return d

    def validate() -> dict | None:
        if not val_list:
            return None
        was = model.training
        model.eval()
        seg = Segmenter(model, {**base_meta, "output": info.output}, runtime="torch-bf16" if bf16 else "torch")
        counts = evaluate(seg, val_list, progress=False)
        model.train(was)
        rec = {k: v for k, v in counts.as_dict().items() if k in ("frames", "accuracy", "precision", "recall",
                                                                  "f1")}
        rec.update(step=step, epoch=epoch)
        return rec

    def save_all(val: dict | None) -> None:
        meta = {**base_meta, "training": training_meta(), "metrics": {"val": val, "best_val": best}}
        save_checkpoint(paths["last"], model, meta, half=cfg.half_weights)
        if val is not None and val["f1"] > best["f1"]:
            best.clear()
            best.update(val)
            meta["metrics"]["best_val"] = dict(best)
            save_checkpoint(paths["best"], model, meta, half=cfg.half_weights)
        elif not val_list:
            save_checkpoint(paths["best"], model, meta, half=cfg.half_weights)
        st = {"model": cfg.model, "weights": model.state_dict(), "optimizer": opt.state_dict(), "step": step,
              "epoch": epoch, "elapsed_s": elapsed, "history": history, "best": dict(best),
              "rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state()}
        tmp = paths["state"].with_name(paths["state"].name + ".tmp")
        torch.save(st, tmp)
        os.replace(tmp, paths["state"])
        plot_curve(history, paths["curve"], f"{cfg.model}: {n} frames, batch {cfg.batch}")

    def done() -> bool:
        if step >= total_steps:
            return True
        return cfg.time_budget_s is not None and elapsed >= cfg.time_budget_s

    def frac() -> float:
        if cfg.time_budget_s is not None:
            return max(step / max(total_steps, 1), elapsed / cfg.time_budget_s) if cfg.max_steps else \
                elapsed / cfg.time_budget_s
        return step / max(total_steps, 1)

    model.train()
    last_save = time.monotonic()
    aug_cfg = augment_profile(cfg.augment_profile)
    bar = tqdm(total=total_steps, initial=step, desc=f"train {cfg.model}", unit="step", disable=not progress)
    last_val = history["val"][-1] if history["val"] else None
    try:
        while not done():
            perm = rng.permutation(n)  # a resumed run starts a fresh epoch permutation
            for b0 in range(0, n, cfg.batch):
                if done():
                    break
                t0 = time.perf_counter()
                idx = np.sort(perm[b0:b0 + cfg.batch])
                imgs, tgts = train_frames.images[idx], train_frames.targets[idx]
                if cfg.augment:
                    imgs, tgts = augment_batch(imgs, tgts, rng, aug_cfg)
                x = torch.from_numpy(np.stack([transform.normalise(im) for im in imgs])).to(device)
                y = torch.from_numpy(tgts.astype(np.float32)).to(device)
                if device.type == "cpu":
                    x = x.contiguous(memory_format=torch.channels_last)
                lr = _lr_at(cfg, frac())
                for g in opt.param_groups:
                    g["lr"] = lr
                with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
                    logits = model(x)
                loss = segmentation_loss(info.output, logits.float(), y)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                step += 1
                elapsed += time.perf_counter() - t0
                loss_v = loss.item()
                history["step"].append(step)
                history["loss"].append(loss_v)
                history["lr"].append(lr)
                bar.update()
                bar.set_postfix(loss=f"{loss_v:.4f}", lr=f"{lr:.0e}",
                                f1=f"{last_val['f1']:.3f}" if last_val else "-")
                if cfg.val_every and step % cfg.val_every == 0:
                    last_val = validate()
                    if last_val:
                        history["val"].append(last_val)
                        log.info("step %d (%.0f s, lr %.0e, loss %.4f): val F1 %.4f precision %.4f recall %.4f",
                                 step, elapsed, lr, float(np.mean(history["loss"][-50:])), last_val["f1"],
                                 last_val["precision"], last_val["recall"])
                    save_all(last_val)
                    last_save = time.monotonic()
                elif time.monotonic() - last_save > cfg.checkpoint_every_s:
                    save_all(None)
                    last_save = time.monotonic()
            else:
                epoch += 1
                last_val = validate()
                if last_val:
                    history["val"].append(last_val)
                    log.info("epoch %d step %d: val F1 %.4f precision %.4f recall %.4f", epoch, step,
                             last_val["f1"], last_val["precision"], last_val["recall"])
                save_all(last_val)
                last_save = time.monotonic()
        if not history["val"] or history["val"][-1]["step"] != step:
            last_val = validate()
            if last_val:
                history["val"].append(last_val)
            save_all(last_val)
    finally:
        bar.close()
    summary = {"model": cfg.model, "out": str(out), "steps": step, "epochs": epoch, "frames": n,
               "val_frames": sum(len(i) for _, i, _ in val_list), "best": best if best["f1"] >= 0 else None,
               "last_val": last_val, "seconds": elapsed, "bf16": bf16, "device": str(device),
               "history": history}
    write_json(paths["metrics"], summary)
    return summary


def run_train(model: str = "dsunet", data: str | Path | Sequence[str | Path] = (),
              val: str | Path | Sequence[str | Path] | None = None, out: str | Path = "runs/model.safetensors",
              epochs: int = 10, batch: int = 4, lr: float = 1e-4, input_hw: tuple[int, int] = (128, 256),
              max_steps: int | None = None, time_budget_s: float | None = None, resume: bool = False,
              init: str | Path | None = None, val_every: int | None = None, max_val_frames: int = 120,
              crop_top: float = 0.40, precision: str = "auto", device: str = "auto", seed: int = 0,
              half_weights: bool = False, threads: int | None = None, augment: bool = True,
              max_frames: int | None = None, prior_correction: bool = True, progress: bool = True,
              augment_profile: str = "basic") -> dict:
    """``bulletdrive train``: open the dataset folders (bulletdrive or TuSimple format), hold out
    validation frames (``val`` folders, else 10% of the data in blocks) and :func:`train`."""
    model_info(model)
    dirs = [data] if isinstance(data, (str, Path)) else list(data)
    if not dirs:
        raise BadInput("--data: at least one dataset folder is needed")
    vdirs = [] if val is None else ([val] if isinstance(val, (str, Path)) else list(val))
    cfg = TrainConfig(model=model, epochs=epochs, batch=batch, lr=lr, input_hw=tuple(input_hw),
                      crop_top=crop_top, max_steps=max_steps, time_budget_s=time_budget_s,
                      max_val_frames=max_val_frames, val_every=val_every, augment=augment,
                      augment_profile=augment_profile, precision=precision, device=device, seed=seed, half_weights=half_weights,
                      prior_correction=prior_correction)
    cfg.transform()  # validates the input size and crop
    from bulletdrive.models.augment import augment_profile as _check_augment

    _check_augment(augment_profile)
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
    return train(cfg, train_sources, val_sources, out, resume=resume, init=init, threads=threads,
                 progress=progress, data_info=data_info)
