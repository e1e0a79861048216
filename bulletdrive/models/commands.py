"""CLI: ``bulletdrive models``, ``train``, ``eval-seg`` and ``export``."""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from bulletdrive.cli_options import BASE_RUNTIMES, add_json, add_quiet, add_runtime
from bulletdrive.errors import BadInput
from bulletdrive.io import dumps_json


def run_models(input_hw: tuple[int, int] = (128, 256)) -> list[dict]:
    """One row per registered architecture: conv layers, parameters, MACs at ``input_hw`` and the paper's
    figures (which the paper gives for an unstated input size)."""
    from bulletdrive.models.complexity import complexity
    from bulletdrive.models.registry import create_model, list_models, model_info

    rows = []
    for name in list_models():
        c = complexity(create_model(name), input_hw)
        paper = model_info(name).paper
        rows.append({"model": name, "output": model_info(name).output, "conv_layers": c.conv_layers,
                     "params": c.params, "params_m": c.params / 1e6, "macs_g": c.macs / 1e9,
                     "input": list(input_hw), "paper_conv_layers": paper.get("conv_layers"),
                     "paper_params_m": paper.get("params_m"), "paper_macs_g": paper.get("macs_g")})
    return rows


def format_models(rows: list[dict]) -> str:
    hw = "x".join(str(v) for v in rows[0]["input"]) if rows else ""
    lines = [f"{'model':8s} {'output':8s} {'conv layers':>11s} {'params [M]':>10s} {'MACs@' + hw + ' [G]':>17s}"
             f" | {'paper: layers':>13s} {'params [M]':>10s} {'MACs [G]':>9s}"]
    for r in rows:
        lines.append(f"{r['model']:8s} {r['output']:8s} {r['conv_layers']:11d} {r['params_m']:10.2f} "
                     f"{r['macs_g']:17.2f} | {r['paper_conv_layers'] or '':>13} "
                     f"{r['paper_params_m'] or '':>10} {r['paper_macs_g'] or '':>9}")
    if len(rows) >= 2:
        by = {r["model"]: r for r in rows}
        if "unet" in by and "dsunet" in by:
            u, d = by["unet"], by["dsunet"]
            lines.append(f"unet/dsunet: params {u['params'] / d['params']:.2f}x (paper 5.16x), MACs "
                         f"{u['macs_g'] / d['macs_g']:.2f}x (paper 6.54x)")
    return "\n".join(lines)


def _models(args: argparse.Namespace) -> int:
    from bulletdrive.models.transform import parse_hw

    rows = run_models(parse_hw(args.input))
    if args.json:
        print(dumps_json(rows))
    else:
        print(format_models(rows))
    return 0


def _train(args: argparse.Namespace) -> int:
    from bulletdrive.models.training import run_train
    from bulletdrive.models.transform import parse_hw

    res = run_train(model=args.model, data=args.data, val=args.val, out=args.out, epochs=args.epochs,
                    batch=args.batch, lr=args.lr, input_hw=parse_hw(args.input), max_steps=args.max_steps,
                    time_budget_s=None if args.time_budget is None else args.time_budget * 60.0,
                    resume=args.resume, init=args.init, val_every=args.val_every,
                    max_val_frames=args.val_frames, crop_top=args.crop_top, precision=args.precision,
                    device=args.device, seed=args.seed, half_weights=args.half, threads=args.threads,
                    augment=not args.no_augment, max_frames=args.max_frames,
                    prior_correction=not args.no_prior_correction, progress=not args.quiet,
                    accumulate=args.accumulate, nproc=args.nproc, augment_profile=args.augment)
    brief = {k: v for k, v in res.items() if k != "history"}
    if os.environ.get("RANK", "0") != "0":  # one of a torchrun group: rank 0 reports
        return 0
    if args.json:
        print(dumps_json(brief))
    else:
        b = res["best"] or res["last_val"]
        f1 = f", best val F1 {b['f1']:.4f} (precision {b['precision']:.4f}, recall {b['recall']:.4f})" if b else ""
        print(f"trained {res['model']}: {res['steps']} steps, {res['epochs']} epochs, {res['seconds']:.0f} s"
              f"{f1} -> {res['out']}", file=sys.stderr)
    return 0


def _eval_seg(args: argparse.Namespace) -> int:
    from bulletdrive.models.evaluation import PAPER_TABLE2_TORCS, run_eval_seg, table2

    res = run_eval_seg(model=args.model, data=args.data, out=args.out, runtime=args.runtime,
                       max_frames=args.max_frames, batch=args.batch, progress=not args.quiet,
                       logit_offset=0.0 if args.raw else None, camera=args.camera,
                       contact_sheet=args.contact_sheet, lane_threshold=args.lane_threshold)
    rows = {f"{res['architecture']} (ours)": res}
    if "lanes" in res:
        rows[f"{res['architecture']} paint width"] = res["lanes"]["paint_width"]
    if res["architecture"] in PAPER_TABLE2_TORCS:
        rows[f"{res['architecture']} (paper)"] = PAPER_TABLE2_TORCS[res["architecture"]]
    text = (f"{res['model']} on {', '.join(res['data'])}: {res['frames']} frames at "
            f"{res['resolution'][0]}x{res['resolution'][1]}, threshold {res['threshold']}\n" + table2(rows))
    if "lanes" in res:
        from bulletdrive.models.evaluation import lanes_text

        text += "\n" + lanes_text(res["lanes"])
    if args.json:
        print(dumps_json(res))
        print(text, file=sys.stderr)
    else:
        print(text)
    return 0


def run_export(model: str, out: str | Path, input_hw: tuple[int, int] | None = None) -> Path:
    """Export a checkpoint (or shipped model name) to ONNX: input ``input`` (N, 3, h, w) normalised, output
    ``prob`` (N, h, w); the checkpoint's metadata (transform etc.) goes into the ONNX metadata."""
    from bulletdrive.models.checkpoint import load_checkpoint
    from bulletdrive.models.export import export_onnx
    from bulletdrive.models.segmenter import resolve_checkpoint

    out = Path(out)
    if out.is_dir():
        raise BadInput(f"--out {out}: expected a file name such as model.onnx")
    model, meta = load_checkpoint(resolve_checkpoint(model))
    hw = input_hw or (meta["transform"]["height"], meta["transform"]["width"])
    return export_onnx(model, meta["output"], hw, out, meta=meta, logit_offset=meta.get("logit_offset", 0.0))


def _export(args: argparse.Namespace) -> int:
    path = run_export(args.model, args.out)
    print(f"wrote {path}", file=sys.stderr)
    return 0


def _register_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train a lane-segmentation network (eq. 1 loss, Adam)",
                       description="Train unet/dsunet on bulletdrive datasets or TuSimple folders. Writes "
                       "OUT (best validation F1), OUT's .last.safetensors, .state.pt (for --resume), "
                       ".curve.png and .metrics.json.")
    p.add_argument("--model", default="dsunet", help="architecture (see `bulletdrive models`)")
    p.add_argument("--data", nargs="+", required=True, metavar="DIR", help="training dataset folder(s)")
    p.add_argument("--val", nargs="+", metavar="DIR",
                   help="validation folder(s) (default: 10%% of --data held out in blocks of 20 frames)")
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--batch", type=int, default=4)
    p.add_argument("--lr", type=float, default=1e-4, help="Adam lr for the first 75%% of the run, then lr/10")
    p.add_argument("--input", default="128x256", metavar="HxW", help="network input size (multiples of 16)")
    p.add_argument("--crop-top", type=float, default=0.40,
                   help="first image row fed to the network, as a fraction of the height (default 0.40)")
    p.add_argument("--max-steps", type=int, help="stop after N optimizer steps")
    p.add_argument("--time-budget", type=float, metavar="MIN", help="stop after MIN minutes of training")
    p.add_argument("--max-frames", type=int, help="use at most N frames of each --data folder")
    p.add_argument("--val-every", type=int, metavar="N", help="also validate + checkpoint every N steps")
    p.add_argument("--val-frames", type=int, default=120, help="validation frames scored (default 120)")
    p.add_argument("--out", required=True, metavar="CKPT", help="checkpoint to write (.safetensors)")
    p.add_argument("--resume", action="store_true", help="continue from CKPT's .state.pt")
    p.add_argument("--init", metavar="CKPT", help="start from these weights (same architecture)")
    p.add_argument("--precision", default="auto", choices=("auto", "fp32", "bf16"),
                   help="autocast precision (auto: bf16 on CUDA and AMX/AVX512-BF16 CPUs)")
    p.add_argument("--device", default="auto", help="auto (CUDA when available), cpu or cuda")
    p.add_argument("--threads", type=int,
                   help="torch threads per process (default: the cores divided by the processes)")
    p.add_argument("--nproc", type=int, default=1, metavar="N",
                   help="train with DistributedDataParallel on N local processes (gloo on CPU, NCCL on GPU); "
                        "across machines use torchrun --nnodes ... -m bulletdrive train instead; --batch is "
                        "the batch of one step over all processes")
    p.add_argument("--accumulate", type=int, default=1, metavar="K",
                   help="gradient accumulation: each process's share of --batch in K micro-batches")
    p.add_argument("--half", action="store_true", help="store float16 weights")
    p.add_argument("--no-augment", action="store_true", help="no photometric/mirror augmentation")
    p.add_argument("--augment", default="basic", choices=("basic", "transfer"),
                   help="augmentation profile: basic (photometric + mirror) or transfer (also affine warps, "
                        "colour style, gamma, blur, JPEG; for real cameras)")
    p.add_argument("--no-prior-correction", action="store_true",
                   help="store logit_offset 0 (raw eq.-1 output) instead of log(N/P) of the training data")
    p.add_argument("--seed", type=int, default=0)
    add_json(p, help="print the summary as JSON")
    add_quiet(p)
    p.set_defaults(func=_train)


def _register_eval_seg(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval-seg", help="pixel accuracy/precision/recall/F1 of a network (paper Table 2)",
                       description="Score a network on dataset folders at camera resolution against the "
                       "exact labels (threshold 0.5); prints the paper's Table 2 rows, writes metrics.json. On "
                       "TuSimple/CULane folders also the official TuSimple and CULane lane metrics of the ego "
                       "pair and the pixel metrics at the paint's projected width.")
    p.add_argument("--model", default="dsunet", help="shipped model name (dsunet, unet) or checkpoint path")
    p.add_argument("--data", nargs="+", required=True, metavar="DIR",
                   help="dataset folder(s): bulletdrive, TuSimple or CULane; or a TuSimple label file (the "
                   "label_data.json of a --format tusimple export is scored like TuSimple)")
    p.add_argument("--out", metavar="DIR", help="folder for metrics.json")
    add_runtime(p, "torch", names=BASE_RUNTIMES, restrict=True)
    p.add_argument("--max-frames", type=int, help="score at most N frames")
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--raw", action="store_true",
                   help="score the raw sigmoid/softmax output (no class-prior logit correction)")
    p.add_argument("--camera", metavar="PRESET|FILE",
                   help="camera of the labelled frames: the paint-width labels project 0.15 m through it and "
                   "the ego pair is decoded by the lane model through it")
    p.add_argument("--lane-threshold", type=float, metavar="P",
                   help="probability at which the ego-pair decoder of the lane metrics takes a pixel as lane "
                        "(default 0.3, chosen on simulated frames; the pixel metrics use 0.5)")
    p.add_argument("--contact-sheet", metavar="PNG", help="write the predictions over the frames as one PNG")
    add_json(p, help="print JSON on stdout (table on stderr)")
    add_quiet(p)
    p.set_defaults(func=_eval_seg)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("models", help="list the segmentation networks: conv layers, parameters, MACs",
                       description="Table of the registered networks with conv-layer count, parameters and "
                       "multiply-accumulates at --input, beside the paper's figures.")
    p.add_argument("--input", default="128x256", metavar="HxW", help="network input size (default 128x256)")
    add_json(p, help="print JSON instead of the table")
    p.set_defaults(func=_models)
    _register_train(sub)
    _register_eval_seg(sub)

    p = sub.add_parser("export", help="export a network to ONNX", description="Export a checkpoint to ONNX "
                       "(input: normalised (N, 3, h, w) float32; output 'prob' (N, h, w)).")
    p.add_argument("--model", default="dsunet", help="shipped model name or checkpoint path")
    p.add_argument("--out", required=True, metavar="FILE.onnx")
    p.set_defaults(func=_export)
