"""Every CLI default equals the default of the library keyword it is passed to.

For each leaf subcommand the handler's source is read (ast): each call ``run_xxx(kw=args.dest, ...)`` (or
``kw=not args.no_x``, or positionally) pairs the option ``dest`` with parameter ``kw`` of the library function,
and the option's default must equal that parameter's ``inspect.signature`` default. Required options and
parameters without a default are not compared; options passed through a conversion (``args.x * 60``) neither."""
from __future__ import annotations

import argparse
import ast
import importlib
import inspect
import sys
import textwrap

from bulletdrive.cli import build_parser


def _leaf_parsers() -> list[tuple[str, argparse.ArgumentParser]]:
    out: list[tuple[str, argparse.ArgumentParser]] = []

    def walk(prefix: list[str], sp: argparse.ArgumentParser) -> None:
        for a in sp._actions:
            if isinstance(a, argparse._SubParsersAction):
                for n, q in a.choices.items():
                    walk(prefix + [n], q)
                return
        out.append((" ".join(prefix), sp))

    walk([], build_parser())
    return out


def _library_calls(handler) -> list[tuple[object, list[tuple[int | str, ast.expr]]]]:
    """``(function, [(position or keyword, value expression), ...])`` per ``run_*`` call in ``handler``."""
    mod = sys.modules[handler.__module__]
    imported = {}
    for node in ast.walk(ast.parse(inspect.getsource(mod))):
        if isinstance(node, ast.ImportFrom) and node.module:
            for a in node.names:
                imported[a.asname or a.name] = (node.module, a.name)
    calls = []
    for node in ast.walk(ast.parse(textwrap.dedent(inspect.getsource(handler)))):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id.startswith("run_"):
            name = node.func.id
            fn = (getattr(importlib.import_module(imported[name][0]), imported[name][1]) if name in imported
                  else getattr(mod, name))
            pairs: list[tuple[int | str, ast.expr]] = list(enumerate(node.args))
            pairs += [(k.arg, k.value) for k in node.keywords if k.arg]
            calls.append((fn, pairs))
    return calls


def _option(v: ast.expr) -> tuple[str | None, bool]:
    """(dest, negated) when ``v`` is ``args.dest`` or ``not args.dest``."""
    neg = isinstance(v, ast.UnaryOp) and isinstance(v.op, ast.Not)
    if neg:
        v = v.operand
    if isinstance(v, ast.Attribute) and isinstance(v.value, ast.Name) and v.value.id == "args":
        return v.attr, neg
    return None, neg


def test_every_cli_default_equals_its_library_default():
    compared, commands, diffs = 0, set(), []
    for command, sp in _leaf_parsers():
        actions = {a.dest: a for a in sp._actions}
        for fn, pairs in _library_calls(sp._defaults["func"]):
            sig = inspect.signature(fn)
            params = list(sig.parameters.values())
            for key, value in pairs:
                dest, neg = _option(value)
                if dest is None or actions[dest].required:
                    continue
                prm = params[key] if isinstance(key, int) else sig.parameters.get(key)
                if prm is None or prm.default is inspect.Parameter.empty:
                    continue
                cli = actions[dest].default
                cli = (not cli) if neg else cli
                compared += 1
                commands.add(command)
                if cli != prm.default:
                    diffs.append(f"{command} --{dest}: CLI {cli!r} != {fn.__name__}({prm.name}={prm.default!r})")
    assert diffs == []
    # not vacuous: the commands with library calls were all read
    assert {"track generate", "collect", "train", "eval-seg", "eval", "calibrate", "drive", "replay",
            "sweep", "calibrate-camera"} <= commands
    assert compared >= 90
