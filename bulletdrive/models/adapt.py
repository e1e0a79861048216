"""``bulletdrive adapt``: unsupervised adaptation of a segmentation network to a user's camera from
unlabelled frames (image folders, image files or videos). No label is ever read.

Methods (``--method``, combined with ``+``):

- ``bn``: re-estimate every batch-norm layer's running mean/variance on the target frames (the network's
  weights are unchanged; the cheapest and safest step: real images have other colour and texture statistics
  than simulated ones).
- ``self``: self-training on confident pseudo-labels. A frozen teacher (the network after ``bn``) labels each
  frame: lane where its probability is above ``--high``, background below ``--low``, ignored in between; the
  student is trained on photometrically and "style" augmented copies of the same frames (colour mixing,
  gamma, blur, JPEG: :data:`bulletdrive.models.augment.AUGMENT_PROFILES`) with eq. 1's class weighting on
  the confident pixels, batch-norm statistics kept fixed.

The output checkpoint records the method, its settings and the frames used (``adaptation`` metadata).
"""
from __future__ import annotations

import argparse
import logging
import re
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

from bulletdrive.cli_options import DefaultsHelpFormatter
from bulletdrive.errors import BadInput

if TYPE_CHECKING:
    import numpy as np

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm")
METHODS = ("bn", "self")


def _natural_key(p: Path) -> tuple:
    return tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", str(p)))


def _read_image(path: Path) -> np.ndarray:
    import cv2
    import numpy as np

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise BadInput(f"--frames: {path}: not a readable image")
    return np.ascontiguousarray(img[..., ::-1])


def iter_frames(sources: Sequence[str | Path], max_frames: int | None = None, stride: int = 1):
    """RGB frames (H, W, 3) uint8 from image files, folders of images (recursive, natural order) and videos,
    every ``stride``-th frame of each video, at most ``max_frames`` in all."""
    import cv2
    import numpy as np

    n = 0
    for src in sources:
        p = Path(src)
        if not p.exists():
            raise BadInput(f"--frames: {p}: no such file or folder")
        if p.is_dir():
            files = sorted((f for f in p.rglob("*") if f.suffix.lower() in IMAGE_SUFFIXES), key=_natural_key)
            if not files:
                raise BadInput(f"--frames: {p}: holds no images ({', '.join(IMAGE_SUFFIXES)})")
            for f in files:
                if max_frames is not None and n >= max_frames:
                    return
                n += 1
                yield _read_image(f)
        elif p.suffix.lower() in IMAGE_SUFFIXES:
            if max_frames is not None and n >= max_frames:
                return
            n += 1
            yield _read_image(p)
        elif p.suffix.lower() in VIDEO_SUFFIXES:
            cap = cv2.VideoCapture(str(p))
            if not cap.isOpened():
                raise BadInput(f"--frames: {p}: cannot open the video")
            k = 0
            try:
                while max_frames is None or n < max_frames:
                    ok, bgr = cap.read()
                    if not ok:
                        break
                    if k % stride == 0:
                        n += 1
                        yield np.ascontiguousarray(bgr[..., ::-1])
                    k += 1
            finally:
                cap.release()
            if k == 0:
                raise BadInput(f"--frames: {p}: no frames could be decoded")
        else:
            raise BadInput(f"--frames: {p}: expected a folder, an image ({', '.join(IMAGE_SUFFIXES)}) or a "
                           f"video ({', '.join(VIDEO_SUFFIXES)})")


def parse_method(method: str) -> tuple[str, ...]:
    parts = tuple(m.strip() for m in method.split("+") if m.strip())
    if not parts or any(m not in METHODS for m in parts):
        raise BadInput(f"--method: expected {'/'.join(METHODS)} joined by '+', e.g. bn+self, got {method!r}")
    return parts


def _lane_logit(output: str, logits: Any) -> Any:
    return logits[:, 0] if output == "sigmoid" else logits[:, 1] - logits[:, 0]


def recalibrate_batchnorm(model: Any, x: Any, batch: int = 16) -> int:
    """Replace every BatchNorm's running statistics by those of the inputs ``x`` (N, 3, h, w) (a cumulative
    average over batches of ``batch``). Returns the number of BN layers re-estimated."""
    import torch

    bns = [m for m in model.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    saved = [(m, m.momentum) for m in bns]
    for m in bns:
        m.reset_running_stats()
        m.momentum = None  # cumulative moving average over all batches
    model.train()
    with torch.no_grad():
        for b0 in range(0, len(x), batch):
            model(x[b0:b0 + batch])
    for m, mom in saved:
        m.momentum = mom
    model.eval()
    return len(bns)


def run_adapt(model: str, frames: Sequence[str | Path], out: str | Path, method: str = "bn+self",
              steps: int = 150, batch: int = 4, lr: float = 2e-5, high: float = 0.7, low: float = 0.15,
              max_frames: int | None = 400, stride: int = 1, seed: int = 0, threads: int | None = None,
              progress: bool = True) -> dict[str, Any]:
    """Adapt ``model`` (shipped name or checkpoint) to the unlabelled ``frames`` and write ``out``
    (.safetensors); returns a summary (frames, method, pseudo-label shares, steps, seconds)."""
    import numpy as np
    import torch

    from bulletdrive.models.checkpoint import load_checkpoint, save_checkpoint
    from bulletdrive.models.segmenter import resolve_checkpoint
    from bulletdrive.models.transform import InputTransform

    methods = parse_method(method)
    outp = _checked_arguments(out, steps, batch, lr, high, low, stride)
    t0 = time.perf_counter()
    if threads:
        torch.set_num_threads(int(threads))
    ckpt = resolve_checkpoint(model)
    net, meta = load_checkpoint(ckpt)
    tf = InputTransform.from_dict(meta["transform"])
    crops = [tf.crop_resize(f) for f in iter_frames(frames, max_frames, stride)]
    if not crops:
        raise BadInput("--frames: no frames to adapt on")
    small = np.stack(crops)
    n = len(small)
    x_all = torch.from_numpy(np.stack([tf.normalise(im) for im in small]))
    summary: dict[str, Any] = {"model": str(ckpt), "frames": n, "method": "+".join(methods),
                               "sources": [str(f) for f in frames]}
    if "bn" in methods:
        summary["bn_layers"] = recalibrate_batchnorm(net, x_all)
    output = meta["output"]
    if "self" in methods and steps > 0:
        pseudo = _pseudo_labels(net, x_all, output, float(meta.get("logit_offset", 0.0)), high, low)
        summary["pseudo_lane_share"] = float((pseudo == 1).mean())
        summary["pseudo_ignored_share"] = float((pseudo == 2).mean())
        losses = _self_train(net, small, pseudo, tf, output, steps, batch, lr, seed, progress)
        summary.update({"steps": steps, "lr": lr, "high": high, "low": low, "batch": batch,
                        "loss_first": losses[0] if losses else None,
                        "loss_last": losses[-1] if losses else None})
    summary["seconds"] = round(time.perf_counter() - t0, 1)
    meta = dict(meta)
    meta["adaptation"] = summary
    outp.parent.mkdir(parents=True, exist_ok=True)
    save_checkpoint(outp, net, meta, half=False)
    summary["out"] = str(outp)
    return summary


def _checked_arguments(out: str | Path, steps: int, batch: int, lr: float, high: float, low: float,
                       stride: int) -> Path:
    """The output path, after rejecting thresholds, counts and a learning rate out of range and an output
    that is not a .safetensors file (:class:`BadInput`)."""
    if not 0.0 <= low < high <= 1.0:
        raise BadInput(f"--low/--high: expected 0 <= low < high <= 1, got {low}, {high}")
    if steps < 0 or batch < 1 or stride < 1 or not lr > 0:
        raise BadInput("--steps >= 0, --batch >= 1, --stride >= 1 and --lr > 0 are required")
    outp = Path(out)
    if outp.suffix != ".safetensors":
        raise BadInput(f"--out {outp}: expected a .safetensors file name")
    if outp.is_dir():
        raise BadInput(f"--out {outp}: is a folder")
    return outp


def _pseudo_labels(net: Any, x_all: Any, output: str, offset: float, high: float, low: float) -> np.ndarray:
    """The teacher's labels of the frames ``x_all`` (N, 3, h, w): 1 lane (probability >= ``high``, mirror
    averaged), 0 background (<= ``low``), 2 ignored; (N, h, w) uint8."""
    import numpy as np
    import torch

    with torch.no_grad():
        probs = []
        for b0 in range(0, len(x_all), 16):
            logit = _lane_logit(output, net(x_all[b0:b0 + 16])) - offset
            p = torch.sigmoid(logit)
            # mirror test-time averaging makes the teacher's labels a little more reliable
            lm = _lane_logit(output, net(torch.flip(x_all[b0:b0 + 16], dims=[3]))) - offset
            probs.append(0.5 * (p + torch.flip(torch.sigmoid(lm), dims=[2])))
        prob = torch.cat(probs).numpy()
    pseudo = np.full(prob.shape, 2, np.uint8)  # 2: ignored
    pseudo[prob >= high] = 1
    pseudo[prob <= low] = 0
    return pseudo


def _self_train(net: Any, small: np.ndarray, pseudo: np.ndarray, tf: Any, output: str, steps: int, batch: int,
                lr: float, seed: int, progress: bool) -> list[float]:
    """``steps`` Adam steps of the student on augmented copies of the frames ``small`` against ``pseudo``
    (eq. 1's class weighting on the confident pixels, batch-norm statistics fixed); the losses per step."""
    import dataclasses

    import numpy as np
    import torch
    from tqdm import tqdm

    from bulletdrive.models.augment import AUGMENT_PROFILES, augment_batch
    from bulletdrive.models.losses import class_weights

    n = len(small)
    # no warps: they would need the ignore map warped too
    aug = dataclasses.replace(AUGMENT_PROFILES["transfer"], affine_p=0.0)
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    net.eval()  # batch-norm statistics stay as estimated; weights train
    for prm in net.parameters():
        prm.requires_grad_(True)
    losses = []
    for _ in tqdm(range(steps), desc="adapt", unit="step", disable=not progress, file=sys.stderr):
        idx = np.sort(rng.choice(n, size=min(batch, n), replace=False))
        imgs, tg = augment_batch(small[idx], pseudo[idx], rng, aug)
        x = torch.from_numpy(np.stack([tf.normalise(im) for im in imgs]))
        t = torch.from_numpy(tg.astype(np.int64))
        valid = t != 2
        if not valid.any():
            continue
        z = _lane_logit(output, net(x))
        y = (t == 1).float()
        w_pos, w_neg = class_weights(y[valid])
        softplus = torch.nn.functional.softplus
        loss_px = w_pos * y * softplus(-z) + w_neg * (1 - y) * softplus(z)
        loss = (loss_px * valid).sum() / valid.sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    net.eval()
    return losses


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "adapt", help="adapt a segmentation network to a camera from unlabelled frames or video",
        description="Unsupervised adaptation from unlabelled frames (no labels are read): batch-norm "
        "statistics re-estimation (bn) and self-training on confident pseudo-labels with style "
        "augmentation (self). Writes a checkpoint usable wherever a model path is accepted.",
        formatter_class=DefaultsHelpFormatter)
    p.add_argument("--model", default="dsunet", help="shipped model name (dsunet, unet) or checkpoint path")
    p.add_argument("--frames", nargs="+", required=True, metavar="DIR_OR_VIDEO",
                   help="image folders (recursive), image files and/or videos")
    p.add_argument("--out", required=True, metavar="CKPT", help="adapted checkpoint (.safetensors)")
    p.add_argument("--method", default="bn+self", help="bn, self or bn+self")
    p.add_argument("--steps", type=int, default=150, help="self-training steps")
    p.add_argument("--batch", type=int, default=4)
    p.add_argument("--lr", type=float, default=2e-5)
    p.add_argument("--high", type=float, default=0.7, help="teacher probability above which a pixel is lane")
    p.add_argument("--low", type=float, default=0.15, help="... below which it is background")
    p.add_argument("--max-frames", type=int, default=400, help="use at most N frames")
    p.add_argument("--stride", type=int, default=1, help="take every N-th video frame")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, help="torch threads")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_handle)


def _handle(args: argparse.Namespace) -> int:
    from bulletdrive.io import dumps_json

    res = run_adapt(model=args.model, frames=args.frames, out=args.out, method=args.method, steps=args.steps,
                    batch=args.batch, lr=args.lr, high=args.high, low=args.low, max_frames=args.max_frames,
                    stride=args.stride, seed=args.seed, threads=args.threads, progress=not args.quiet)
    if args.json:
        print(dumps_json(res))
    elif not args.quiet:
        print(f"adapted {res['model']} on {res['frames']} frames ({res['method']}, {res['seconds']:.0f} s) "
              f"-> {res['out']}", file=sys.stderr)
    return 0
