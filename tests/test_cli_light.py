"""``bulletdrive --help`` stays light: building the parser imports none of the heavy dependencies (structural,
not a timing test; the user-time figure is ``bench``'s ``cli_help_user_s``)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
HEAVY = ("torch", "pybullet", "scipy", "sklearn", "cv2", "matplotlib", "casadi", "ray", "gymnasium", "numpy",
         "filterpy", "trimesh", "PIL", "onnxruntime", "openvino")

PROBE = f"""
import json, sys
import bulletdrive.cli
bulletdrive.cli.build_parser()
print(json.dumps(sorted({{m.split('.')[0] for m in sys.modules}} & set({list(HEAVY)!r}))))
"""


def _loaded_after(code: str) -> list[str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, env=env,
                         cwd=ROOT).stdout
    return json.loads(out.strip().splitlines()[-1])


def test_build_parser_imports_no_heavy_dependency():
    assert _loaded_after(PROBE) == []


def test_subpackages_import_lazily_with_the_same_names():
    code = """
import json, sys
import bulletdrive.control, bulletdrive.data, bulletdrive.perception, bulletdrive.track, bulletdrive.models
print(json.dumps(sorted({m.split('.')[0] for m in sys.modules} & set(%r))))
""" % (list(HEAVY),)
    assert _loaded_after(code) == []
    import bulletdrive.control as control
    import bulletdrive.perception as perception
    import bulletdrive.track as track

    for mod in (control, perception, track):
        for name in mod.__all__:
            assert getattr(mod, name) is not None, (mod.__name__, name)
