"""Options shared by the subcommands (``--json``, ``--quiet``, ``--runtime``, ``--renderer``), declared once.

Standard library only, so building the parser stays light: the vocabularies are static tuples here, and
``tests/test_cli_options.py`` checks them against the registries they mirror (the segmenter runtimes of
:mod:`bulletdrive.models.segmenter` / :mod:`bulletdrive.models.fast`, the renderer kinds of
:mod:`bulletdrive.sim.render`)."""
from __future__ import annotations

import argparse
from typing import Any

BASE_RUNTIMES: tuple[str, ...] = ("torch", "torch-fused", "torch-bf16", "onnxruntime")
"""The segmenter runtimes that need only torch and onnxruntime (``models.segmenter.RUNTIMES``)."""
RUNTIMES: tuple[str, ...] = BASE_RUNTIMES + ("openvino", "openvino-bf16", "openvino-int8", "onnxruntime-nospin",
                                             "fast")
"""Every segmenter runtime name (``models.segmenter.all_runtimes()``); ``fast``: see ``models.fast``."""
RENDERERS: tuple[str, ...] = ("auto", "egl", "tiny")
"""Renderer kinds (``sim.render.RENDERER_KINDS``)."""


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Help that shows an option's default once: appended as ``(default: X)`` unless the help text already
    names it, and never for a flag, a required option or one without a default."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        d = action.default
        if ("default" in text or d is None or d is argparse.SUPPRESS or isinstance(d, bool) or action.required
                or not action.option_strings):
            return text
        return f"{text} (default: %(default)s)" if text else "(default: %(default)s)"


def command_line() -> str:
    """This process's command line as a user would type it (``bulletdrive drive --seed 3``), for reports."""
    import shlex
    import sys

    return "bulletdrive " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def add_json(p: argparse.ArgumentParser, help: str = "print the result as JSON on stdout") -> Any:
    """``--json``: a flag (store_true) asking for JSON on stdout instead of the human-readable output."""
    return p.add_argument("--json", action="store_true", help=help)


def add_quiet(p: argparse.ArgumentParser, help: str = "no progress bar") -> Any:
    """``--quiet``: a flag (store_true) that turns off the progress bar (and what ``help`` says)."""
    return p.add_argument("--quiet", action="store_true", help=help)


def add_runtime(p: argparse.ArgumentParser, default: str | None, help: str = "", names: tuple[str, ...] = RUNTIMES,
                flag: str = "--runtime", restrict: bool = False) -> Any:
    """``--runtime NAME``: a segmenter runtime out of ``names``, listed in the help. The library checks the
    name (a one-line :class:`~bulletdrive.errors.BadInput`, exit 2); ``restrict`` makes argparse refuse
    others instead (a command that takes fewer than all)."""
    text = f"segmenter runtime: {', '.join(names)}" + (f" (default {default})" if default else "")
    return p.add_argument(flag, default=default, choices=names if restrict else None, metavar="NAME",
                          help=f"{help}; {text}" if help else text)


def add_renderer(p: argparse.ArgumentParser, default: str = "auto") -> Any:
    """``--renderer KIND``: the rendering back end (``auto`` tries EGL, then TinyRenderer)."""
    return p.add_argument("--renderer", default=default, choices=RENDERERS,
                          help=f"rendering back end (default {default})")
