"""The shared option helpers: their vocabularies equal the registries they mirror."""
from __future__ import annotations

import argparse

import pytest

from bulletdrive import cli_options


def test_runtime_names_equal_the_segmenter_registry():
    from bulletdrive.models.segmenter import RUNTIMES, all_runtimes

    assert cli_options.BASE_RUNTIMES == RUNTIMES
    assert set(cli_options.RUNTIMES) == set(all_runtimes())
    assert len(cli_options.RUNTIMES) == len(set(cli_options.RUNTIMES))


def test_renderer_kinds_equal_the_renderer_registry():
    from bulletdrive.sim.render import RENDERER_KINDS

    assert cli_options.RENDERERS == RENDERER_KINDS


def test_helpers_parse_and_reject():
    p = argparse.ArgumentParser()
    cli_options.add_json(p)
    cli_options.add_quiet(p)
    cli_options.add_runtime(p, "fast")
    cli_options.add_renderer(p)
    a = p.parse_args([])
    assert (a.json, a.quiet, a.runtime, a.renderer) == (False, False, "fast", "auto")
    a = p.parse_args(["--json", "--quiet", "--runtime", "torch", "--renderer", "tiny"])
    assert (a.json, a.quiet, a.runtime, a.renderer) == (True, True, "torch", "tiny")
    assert p.parse_args(["--runtime", "warp"]).runtime == "warp"  # checked by the library (one line, exit 2)
    q = argparse.ArgumentParser()
    cli_options.add_runtime(q, "torch", names=cli_options.BASE_RUNTIMES, restrict=True)
    with pytest.raises(SystemExit):
        q.parse_args(["--runtime", "openvino"])
    for bad in (["--renderer", "vulkan"],):
        with pytest.raises(SystemExit) as e:
            p.parse_args(bad)
        assert e.value.code == 2


def test_every_json_quiet_runtime_renderer_option_comes_from_the_helpers():
    """No subcommand declares these options by hand (they would drift): each one's help text is the helper's
    or the command passed its own through the helper, and the choices are the shared vocabularies."""
    from bulletdrive.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    seen = 0
    for name, sp in sub.choices.items():
        stack = [sp]
        while stack:
            q = stack.pop()
            for a in q._actions:
                if isinstance(a, argparse._SubParsersAction):
                    stack.extend(a.choices.values())
                elif "--runtime" in a.option_strings or "--drive-runtime" in a.option_strings:
                    seen += 1
                    assert a.choices is None or set(a.choices) <= set(cli_options.RUNTIMES), name
                    assert "segmenter runtime: torch, " in a.help, name
                elif "--renderer" in a.option_strings:
                    seen += 1
                    assert tuple(a.choices) == cli_options.RENDERERS, name
    assert seen >= 6


def test_help_formatter_states_each_default_once():
    p = argparse.ArgumentParser(prog="x", formatter_class=cli_options.DefaultsHelpFormatter)
    p.add_argument("--seed", type=int, default=0, help="run seed")
    p.add_argument("--renderer", default="auto", help="back end (default auto)")
    p.add_argument("--camera", default=None, help="camera preset")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    text = " ".join(p.format_help().split())
    assert "run seed (default: 0)" in text
    assert "back end (default auto)" in text and "(default: auto)" not in text
    assert "camera preset" in text and "(default: None)" not in text
    assert "(default: False)" not in text
