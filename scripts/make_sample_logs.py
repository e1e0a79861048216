"""The sample logs shipped in replay/ (see replay/SAMPLES.md): the comma2k19 ROS 2 MCAP (copied), and the
first SECONDS of the Udacity P4 video as an MCAP with H.264 CompressedVideo frames, the calibrated
CameraInfo (K and the lens distortion), /tf_static and the camera model (the ``udacity`` camera preset).

    python scripts/make_sample_logs.py ../shared/data/real replay
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

SECONDS = 3.0


def main(real: str, out: str) -> None:
    from bulletdrive.cameras import load_camera
    from bulletdrive.replay.record import McapRecorder
    from bulletdrive.video import read_frames

    real_dir, out_dir = Path(real), Path(out)
    shutil.copyfile(real_dir / "mcap" / "comma2k19_rav4_seg40_ros2.mcap", out_dir / "comma2k19_rav4_seg40.mcap")
    cam = load_camera("udacity")
    video = real_dir / "udacity_p4" / "seg0_0-8s_hortovanyi.mp4"
    with McapRecorder(out_dir / "udacity_p4_seg0_3s.mcap", cam, image_format="h264", fps=25.0) as rec:
        rec.write_camera_info(0.0)
        for t, rgb in read_frames(video):
            if t >= SECONDS - 1e-6:
                break
            rec.write_image(t, rgb)
    for p in sorted(out_dir.glob("*.mcap")):
        print(p, p.stat().st_size, "bytes")


if __name__ == "__main__":
    main(*sys.argv[1:3])
