"""CLI: ``bulletdrive calibrate-camera`` and ``bulletdrive camera list|show``."""
from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from bulletdrive.cli_options import add_json
from bulletdrive.errors import BadInput
from bulletdrive.io import dumps_json


def _calibrate(args: argparse.Namespace) -> int:
    from bulletdrive.cameras.calibrate import run_calibrate_camera

    mount = {k: v for k, v in (("x_m", args.mount_x_m), ("z_m", args.height_m), ("pitch_deg", args.pitch_deg))
             if v is not None}
    res = run_calibrate_camera(args.images_dir, args.out, board=args.board, square_m=args.square_m,
                               name=args.name or "", mount=mount or None)
    if args.json:
        print(dumps_json(res))
    else:
        K = res["K"]
        print(f"calibrated from {res['found']} of {res['images']} images (board not found in "
              f"{', '.join(res['not_found']) or 'none'}): RMS reprojection error {res['rms_px']:.3f} px, "
              f"fx {K[0][0]:.1f} fy {K[1][1]:.1f} cx {K[0][2]:.1f} cy {K[1][2]:.1f}, dist "
              f"{', '.join(f'{x:.4f}' for x in res['dist'])}"
              + (f"; other image sizes: {res['other_size_alignment']}" if res["other_size_alignment"] else "")
              + f" -> {res['out']}")
    return 0


def camera_summary(cam: Any) -> dict[str, Any]:
    """JSON-friendly description of a camera (intrinsics, distortion, mount in degrees, fields of view)."""
    m = cam.mount
    return {"width": cam.width, "height": cam.height, "fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy,
            "distortion": list(cam.dist),
            "fov_x_deg": math.degrees(2 * math.atan(0.5 * cam.width / cam.fx)),
            "fov_y_deg": math.degrees(2 * math.atan(0.5 * cam.height / cam.fy)),
            "mount": {"x_m": m.x_m, "y_m": m.y_m, "z_m": m.z_m, "pitch_deg": math.degrees(m.pitch_rad),
                      "yaw_deg": math.degrees(m.yaw_rad), "roll_deg": math.degrees(m.roll_rad)},
            "horizon_v_px": cam.horizon_v()}


def _camera(args: argparse.Namespace) -> int:
    from bulletdrive.cameras import list_presets, load_camera

    if args.action == "list":
        names = list_presets()
        rows = [dict(name=n, **camera_summary(load_camera(n))) for n in names]
        if args.json:
            print(dumps_json(rows))
        else:
            for r in rows:
                print(f"{r['name']:10s} {r['width']}x{r['height']}  fx {r['fx']:.1f}  fov {r['fov_x_deg']:.1f}x"
                      f"{r['fov_y_deg']:.1f} deg  distortion {'yes' if r['distortion'] else 'no'}  "
                      f"height {r['mount']['z_m']:.2f} m  pitch {r['mount']['pitch_deg']:.2f} deg")
        return 0
    if not args.camera:
        raise BadInput("camera show: give a preset name or camera file")
    info = camera_summary(load_camera(args.camera, where="camera show"))
    print(dumps_json(info))
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser("calibrate-camera", help="intrinsics + lens distortion from chessboard images (OpenCV)",
                       description="Find the chessboard in every image of IMAGES_DIR (findChessboardCorners + "
                       "cornerSubPix), calibrate (calibrateCamera: K and k1 k2 p1 p2 k3) from all images where "
                       "it was found, report the RMS reprojection error and write a camera file.")
    p.add_argument("images_dir", metavar="IMAGES_DIR")
    p.add_argument("--board", default="9x6", help="inner corners COLSxROWS (default 9x6)")
    p.add_argument("--square-m", type=float, default=0.025, help="square size [m] (does not change K)")
    p.add_argument("--out", required=True, metavar="CAMERA.toml", help="camera file to write (.toml/.json)")
    p.add_argument("--name", help="camera name written into the file (default: the file stem)")
    p.add_argument("--height-m", type=float, help="mount height above the ground [m] (default 1.3)")
    p.add_argument("--pitch-deg", type=float, help="mount pitch, positive looking down [deg] (default 5)")
    p.add_argument("--mount-x-m", type=float, help="mount ahead of the CG [m] (default 0.8)")
    add_json(p, help="print the calibration summary as JSON")
    p.set_defaults(func=_calibrate)

    p = sub.add_parser("camera", help="list or show camera presets / files",
                       description="`camera list`: the shipped presets; `camera show NAME|FILE`: one camera's "
                       "intrinsics, distortion, mount, fields of view and horizon row as JSON.")
    p.add_argument("action", choices=("list", "show"))
    p.add_argument("camera", nargs="?", metavar="NAME|FILE")
    add_json(p, help="JSON output for list")
    p.set_defaults(func=_camera)
