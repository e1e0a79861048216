"""Property-based tests (Hypothesis, the derandomised "ci" profile of tests/conftest.py) for the readers and
the config loader: whatever the bytes or values, the result is a valid object or one :class:`BadInput` line,
never another exception."""
from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from bulletdrive.config import from_dict, load_toml
from bulletdrive.errors import BadInput
from bulletdrive.io import loads_json

from .corpus import Corpus, flip_bytes

scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**12, 10**12), st.floats(allow_nan=True),
                    st.text(max_size=8))
values = st.recursive(scalars, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=6), c,
                                                                                   max_size=4), max_leaves=12)


def _one_line(e: BaseException) -> None:
    assert "\n" not in str(e) and str(e)


def _config_classes():
    from bulletdrive.control.longitudinal import LongitudinalConfig
    from bulletdrive.control.mpc import MPCConfig
    from bulletdrive.control.path_hold import PathHoldConfig
    from bulletdrive.perception.config import PerceptionConfig
    from bulletdrive.replay.profile import ReplayProfile
    from bulletdrive.track.spec import TrackSpec

    return [MPCConfig, LongitudinalConfig, PathHoldConfig, PerceptionConfig, ReplayProfile, TrackSpec]


CONFIGS = _config_classes()


@pytest.mark.parametrize("cls", CONFIGS, ids=[c.__name__ for c in CONFIGS])
@given(data=st.data())
def test_config_loader_gives_a_valid_config_or_one_line(cls, data) -> None:
    import dataclasses

    names = [f.name for f in dataclasses.fields(cls)]
    keys = st.sampled_from(names) | st.text(max_size=6)
    d = data.draw(st.dictionaries(keys, values, max_size=4))
    try:
        cfg = from_dict(cls, d, where="cfg.toml")
    except BadInput as e:
        _one_line(e)
        return
    for f in dataclasses.fields(cfg):  # an accepted config holds no NaN/inf where a finite default is
        v = getattr(cfg, f.name)
        if isinstance(v, float) and math.isfinite(f.default if isinstance(f.default, float) else 0.0):
            assert math.isfinite(v), (f.name, v)


@given(st.binary(max_size=300))
def test_toml_loader_on_random_bytes(data) -> None:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "c.toml"
        p.write_bytes(data)
        try:
            load_toml(p)
        except BadInput as e:
            _one_line(e)


@given(st.text(max_size=200) | st.builds(lambda n: "[" * n + "]" * n, st.integers(0, 20_000)))
def test_json_loader_on_random_text(text) -> None:
    try:
        loads_json(text, "x.json")
    except BadInput as e:
        _one_line(e)


@given(st.binary(max_size=400), st.sampled_from(["", "jpeg", "png", "bgr8; jpeg compressed bgr8", "tiff"]))
def test_compressed_image_decoder(data, fmt) -> None:
    from bulletdrive.replay.images import ImageDecodeError, decode_compressed

    for payload in (data, b"\xff\xd8\xff\xe0" + data, b"\x89PNG\r\n\x1a\n" + data):
        try:
            rgb = decode_compressed(payload, fmt)
        except ImageDecodeError as e:
            _one_line(e)
        else:
            assert rgb.dtype == np.uint8 and rgb.ndim == 3 and rgb.shape[2] == 3


@given(st.binary(max_size=200), st.integers(-5, 70_000), st.integers(-5, 70_000), st.integers(0, 2**32 - 1),
       st.sampled_from(["rgb8", "bgr8", "mono8", "mono16", "bayer_rggb8", "yuv422", "nv12", ""]), st.booleans())
def test_raw_image_decoder(data, width, height, step, encoding, big) -> None:
    from bulletdrive.replay.images import ImageDecodeError, decode_raw

    try:
        rgb = decode_raw(data, width, height, encoding, step, big)
    except ImageDecodeError as e:
        _one_line(e)
    else:
        assert rgb.shape == (height, width, 3) and rgb.dtype == np.uint8


@given(st.lists(st.text(max_size=40) | st.builds(lambda v: __import__("json").dumps(v), values), max_size=4))
def test_label_loader(lines) -> None:
    from bulletdrive.replay.labels import load_labels

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "l.json"
        p.write_text("\n".join(lines))
        try:
            load_labels(p)
        except BadInput as e:
            _one_line(e)


@pytest.fixture(scope="module")
def small_log(tmp_path_factory) -> bytes:
    c = Corpus(tmp_path_factory.mktemp("prop"))
    return c.log(frames=2, chunk_size=2048).read_bytes()


@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 40), cut=st.floats(0.0, 1.0))
def test_mcap_reader_on_mutated_logs(small_log, seed, n, cut) -> None:
    """``McapLog`` + the message iterator + the decoders on a flipped and possibly cut log: a BadInput line,
    or a log whose messages read up to a LogFault."""
    from bulletdrive.replay.reader import LogFault, McapLog, make_decoder

    data = flip_bytes(small_log, np.random.default_rng(seed), n)
    data = data[: max(1, int(len(data) * cut))] if cut < 0.9 else data
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "m.mcap"
        p.write_bytes(data)
        try:
            log = McapLog(p)
            log.info()
            decoders = {}
            for ch in log.channels.values():
                try:
                    decoders[ch.topic] = make_decoder(ch)
                except BadInput as e:
                    _one_line(e)
            try:
                for ch, _, payload in log.messages(list(log.topics)):
                    if ch.topic in decoders:
                        try:
                            decoders[ch.topic](payload)
                        except Exception:  # noqa: BLE001 - a corrupt payload: replay skips that frame
                            pass
            except LogFault as e:
                _one_line(e)
        except BadInput as e:
            _one_line(e)
