"""scripts/paint_visibility.py: labelled paint brighter than the road beside it is visible, paint of the road's
grey is invisible, darker paint is counted as darker."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
from PIL import Image


def test_paint_visibility_shares(tmp_path, repo_root) -> None:
    (tmp_path / "images").mkdir()
    (tmp_path / "masks").mkdir()
    records = []
    for i, paint_grey in enumerate((220, 100, 60)):  # on a road of grey 100: visible, invisible, darker
        rgb = np.full((40, 80, 3), 100, np.uint8)
        mask = np.zeros((40, 80), np.uint8)
        mask[10:30, 38:42] = 255
        rgb[mask > 0] = paint_grey
        Image.fromarray(rgb).save(tmp_path / "images" / f"{i:06d}.png")
        Image.fromarray(mask).save(tmp_path / "masks" / f"{i:06d}.png")
        records.append({"id": i, "files": {"image": f"images/{i:06d}.png", "mask": f"masks/{i:06d}.png"}})
    (tmp_path / "frames.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    out = subprocess.run([sys.executable, str(repo_root / "scripts" / "paint_visibility.py"), str(tmp_path),
                          "--stride", "1", "--json"], capture_output=True, text=True, check=True)
    d = json.loads(out.stdout)
    assert d["frames"] == 3 and d["labelled_px"] == 3 * 80
    assert d["share"] == {"visible": 0.3333, "invisible": 0.3333, "darker": 0.3333}
    assert d["frames_mostly_invisible"] == 1
