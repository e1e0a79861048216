"""Scene profiles: presets, strict TOML (unknown keys, bad ranges -> BadInput, CLI exit 2 with one line) and
seeded per-unit draws that leave the plain scene's random streams as they were."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from bulletdrive.data.randomize import DomainRandomization
from bulletdrive.errors import BadInput
from bulletdrive.scene import PRESETS, SceneProfile, load_scene
from bulletdrive.scene.session import SceneUnit
from bulletdrive.sim.camera import Camera


class _Track:
    class spec:
        line_width_m = 0.15


def test_presets_and_plain_is_plain() -> None:
    assert load_scene("plain") is PRESETS["plain"] and load_scene(None).is_plain
    real = load_scene("realistic")
    assert not real.is_plain and real.builds_scenery and real.effects.enabled
    assert real.randomization == DomainRandomization()  # the per-frame randomisation lives in the profile


def test_toml_overrides_a_base(tmp_path) -> None:
    f = tmp_path / "mine.toml"
    f.write_text('base = "realistic"\nvariants = 2\n[road]\nconcrete_p = 1.0\n[randomization]\nenabled = false\n')
    prof = load_scene(f)
    assert prof.name == "mine" and prof.variants == 2 and prof.road.concrete_p == 1.0
    assert prof.road.enabled and prof.roadside.enabled and not prof.randomization.enabled
    assert SceneProfile.from_dict(prof.to_dict()) == prof  # round trip through plain dicts


@pytest.mark.parametrize("text, words", [
    ("[road]\nconcrte_p = 0.5\n", "unknown key 'concrte_p'"),
    ("[road]\ntone = [1.2, 0.8]\n", "low <= high"),
    ("[effects]\nhood_p = 1.5\n", "probability"),
    ("variants = 0\n", "variants"),
    ("[paint]\nmin_contrast = 0.5\n", "min_contrast: expected 0 or 1-3"),
    ('base = "fancy"\n', "base"),
    ("[light\n", "not valid TOML"),
])
def test_bad_profiles_are_bad_input(tmp_path, text, words) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(BadInput, match=words.replace("[", r"\[")):
        load_scene(f)


def test_unknown_name_is_bad_input() -> None:
    with pytest.raises(BadInput, match="plain, realistic"):
        load_scene("fancy")


def test_cli_bad_scene_exits_2_with_one_line(tmp_path, repo_root) -> None:
    f = tmp_path / "bad.toml"
    f.write_text("[roadside]\nbarrier_p = -1\n")
    env = {**os.environ, "PYTHONPATH": str(repo_root)}
    r = subprocess.run([sys.executable, "-m", "bulletdrive", "collect", "--frames", "2", "--out",
                        str(tmp_path / "out"), "--scene", str(f)], capture_output=True, text=True, env=env,
                       cwd=repo_root, timeout=120)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip() and not ln.startswith("pybullet build")]
    assert len(lines) == 1 and "barrier_p" in lines[0]
    assert not (tmp_path / "out").exists()


def test_plain_draws_keep_the_original_streams() -> None:
    """SceneUnit.draw on the plain scene draws exactly what DomainRandomization drew before scenes existed."""
    ss = np.random.SeedSequence(entropy=7, spawn_key=(1, 2))
    su = SceneUnit.draw(PRESETS["plain"], ss, _Track(), Camera())
    a, b = np.random.SeedSequence(entropy=7, spawn_key=(1, 2)).spawn(2)
    dr = DomainRandomization()
    assert su.unit_dr == dr.draw_unit(np.random.default_rng(a), _Track())
    fr, fx = su.draw_frame()
    assert fr == dr.draw_frame(np.random.default_rng(b), Camera())
    assert fx.noise_std == 0 and fx.jpeg_quality == 0 and su.look is None and su.to_dict() == {}


def test_realistic_draws_are_seeded_and_in_range() -> None:
    prof = PRESETS["realistic"]
    units = [SceneUnit.draw(prof, np.random.SeedSequence(3), _Track(), Camera()) for _ in range(2)]
    assert units[0].to_dict() == units[1].to_dict() and units[0].draw_frame() == units[1].draw_frame()
    seen_fov = set()
    for k in range(30):
        su = SceneUnit.draw(prof, np.random.SeedSequence(k), _Track(), Camera())
        c = su.camera
        assert prof.camera.fov_y_deg[0] <= c.fov_y_deg <= prof.camera.fov_y_deg[1]
        assert prof.camera.height_m[0] <= c.mount.z_m <= prof.camera.height_m[1]
        assert 0 <= su.variant < prof.variants
        _, fx = su.draw_frame()
        assert prof.effects.noise_std[0] <= fx.noise_std <= prof.effects.noise_std[1]
        assert fx.jpeg_quality == 0 or 35 <= fx.jpeg_quality <= 90
        seen_fov.add(round(c.fov_y_deg, 3))
        assert su.agent_shapes and all(4.0 <= ln <= 16.0 and 1.7 <= w <= 2.5 for ln, w, _ in su.agent_shapes)
    assert len(seen_fov) == 30
    lengths = [ln for k in range(10) for ln, _, _ in SceneUnit.draw(prof, np.random.SeedSequence(k), _Track(),
                                                                   Camera()).agent_shapes]
    assert min(lengths) < 5.0 and max(lengths) > 9.0  # cars, vans and trucks
    drive = SceneUnit.for_drive(prof, 5, _Track(), Camera())
    assert drive.camera == Camera()  # a drive keeps the camera its perception is calibrated to


def test_realistic_camera_ranges_hold_the_real_camera_presets():
    import math

    from bulletdrive.cameras import load_camera

    c = PRESETS["realistic"].camera
    for name in ("tusimple", "udacity"):
        cam = load_camera(name)
        fov = math.degrees(2 * math.atan(0.5 * cam.height / cam.fy))
        assert c.fov_y_deg[0] <= fov <= c.fov_y_deg[1], (name, fov)
        assert c.pitch_deg[0] <= math.degrees(cam.mount.pitch_rad) <= c.pitch_deg[1], name
        assert c.height_m[0] <= cam.mount.z_m <= c.height_m[1], name


def test_the_projects_scene_profiles_load(repo_root):
    """scenes/*.toml (the shipped recipe's training and check scenes) are valid realistic profiles whose
    camera ranges lie inside the realistic preset's; the fixed check camera is the default drive camera."""
    import math

    files = sorted((repo_root / "scenes").glob("*.toml"))
    assert len(files) >= 4
    wide = PRESETS["realistic"].camera
    for f in files:
        prof = load_scene(str(f))
        assert prof.name == f.stem and prof.builds_scenery, f.name
        for key in ("fov_y_deg", "height_m", "pitch_deg", "roll_deg"):
            lo, hi = getattr(prof.camera, key)
            w_lo, w_hi = getattr(wide, key)
            assert w_lo <= lo <= hi <= w_hi, (f.name, key)
    fixed = load_scene(str(repo_root / "scenes" / "drive_camera_fixed.toml")).camera
    cam = Camera()
    assert all(math.isclose(v, cam.fov_y_deg) for v in fixed.fov_y_deg) and fixed.roll_deg == (0, 0)
    assert fixed.height_m == (cam.mount.z_m, cam.mount.z_m)
    assert math.isclose(fixed.pitch_deg[0], math.degrees(cam.mount.pitch_rad))
