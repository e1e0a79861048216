"""Replay speed on real 1280x720 camera frames with the default runtime: the 20 JPEG frames of the TuSimple
clip in ``../shared/data/real/tusimple_clip_0313`` (passed through as CompressedImage payloads, repeated to
``--frames``) written to an MCAP log, then ``bulletdrive replay`` with its defaults (DSUNet, ``--runtime fast``)
with and without the annotated-MCAP output. Prints frames/s (wall, start-up included; and steady: the per-frame
work after the first frame) and the median decode / CNN / PP times.

    nice -n 10 python scripts/bench_replay_real.py --frames 100 [--runtime fast] [--json]

Speed only: the labels of these frames are test data and are not read here.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CLIP = Path(os.environ.get("BULLETDRIVE_SHARED", REPO.parent / "shared")) / "data/real/tusimple_clip_0313/clips"


def write_log(path: Path, frames: int) -> tuple[int, int]:
    import cv2
    from mcap.writer import Writer

    from bulletdrive.replay import ros2_schemas as rs

    jpgs = sorted(CLIP.glob("*/*/*.jpg"), key=lambda p: (p.parent.name, int(p.stem)))
    if not jpgs:
        raise SystemExit(f"no TuSimple clip frames under {CLIP}")
    h, w = cv2.imread(str(jpgs[0])).shape[:2]
    with open(path, "wb") as f:
        wr = Writer(f)
        wr.start(profile="ros2", library="bench_replay_real")
        sid = wr.register_schema(rs.COMPRESSED_IMAGE, "ros2msg", rs.schema_text(rs.COMPRESSED_IMAGE).encode())
        cid = wr.register_channel("/camera/image/compressed", "cdr", sid)
        for i in range(frames):
            t = 1_000_000_000 + i * 50_000_000
            msg = {"header": rs.header(t * 1e-9, "camera"), "format": "jpeg",
                   "data": jpgs[i % len(jpgs)].read_bytes()}
            wr.add_message(cid, log_time=t, publish_time=t, data=rs.encode(rs.COMPRESSED_IMAGE, msg))
        wr.finish()
    return w, h


def _steady_fps(frames_csv: Path) -> float:
    """Frames per second of the per-frame work (decode + perception + write, frames.csv) after the first
    frame: the rate of a long log, where start-up (imports, model compile) and the final plots do not count."""
    import csv

    with open(frames_csv, newline="") as f:
        rows = list(csv.DictReader(f))[1:]
    ms = sum(float(r["decode_ms"]) + float(r["perception_ms"]) + float(r["write_ms"]) for r in rows)
    return 1e3 * len(rows) / ms if ms > 0 else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--runtime", default="fast")
    ap.add_argument("--model", default="dsunet")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    from bulletdrive.models.fast import fast_backend
    from bulletdrive.replay.replay import run_replay

    out: dict = {"frames": args.frames, "runtime": args.runtime, "model": args.model, "cpus": os.cpu_count()}
    with tempfile.TemporaryDirectory() as d:
        log = Path(d) / "tusimple_0313.mcap"
        out["width"], out["height"] = write_log(log, args.frames)
        for annotate in (False, True):
            t0 = time.perf_counter()
            m = run_replay(log, model=args.model, runtime=args.runtime, controller=None, annotate=annotate,
                           out=Path(d) / f"o{int(annotate)}", progress=False)
            out["annotate" if annotate else "no_annotate"] = {
                "wall_s": round(time.perf_counter() - t0, 2), "replay_fps": m["replay_fps"],
                "decode_ms_median": m["decode_ms_median"], "cnn_ms_median": m["cnn_ms_median"],
                "pp_ms_median": m["pp_ms_median"], "write_ms_median": m["write_ms_median"],
                "decode_cnn_pp_fps": 1e3 / (m["decode_ms_median"] + m["cnn_ms_median"] + m["pp_ms_median"]),
                "steady_fps": _steady_fps(Path(d) / f"o{int(annotate)}" / "frames.csv")}
    from bulletdrive.models.checkpoint import load_checkpoint
    from bulletdrive.models.segmenter import resolve_checkpoint

    model, meta = load_checkpoint(resolve_checkpoint(args.model))
    tr = meta["transform"]
    out["fast_backend"] = fast_backend(model, (tr["height"], tr["width"]), float(meta.get("logit_offset", 0.0)))
    print(json.dumps(out, indent=2) if args.json else out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
