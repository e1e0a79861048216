"""The docs describe the code as it is.

docs/architecture.md and docs/design.md follow a simple form (stated at the top of architecture.md):
- a backticked dotted name ``bulletdrive.x.y`` (optionally followed by ``(...)``) names an object that exists;
- a ``python`` block of architecture.md starts with ``# bulletdrive.MODULE``; every unindented line in it that
  begins with ``name(`` or ``Class.name(`` is a signature of that module's object (several may share a line,
  separated by ``; ``): the object exists and every parameter name shown is one of its parameters (``...``
  stands for parameters left out).
And every "design §N" a package docstring cites is a section of docs/design.md."""
from __future__ import annotations

import importlib
import inspect
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
DOTTED = re.compile(r"`(bulletdrive(?:\.\w+)+)(?:\([^`]*\))?`")
BLOCK = re.compile(r"```python\n(.*?)```", re.S)
SIGNATURE = re.compile(r"([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)?)\(")


def resolve(dotted: str) -> object:
    """The object a dotted name ``bulletdrive.mod.attr...`` names (the longest importable module prefix, then
    attributes); AttributeError / ImportError when it does not exist."""
    parts = dotted.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ModuleNotFoundError:
            continue
        for attr in parts[k:]:
            obj = getattr(obj, attr)
        return obj
    raise ImportError(dotted)


def _split_top(text: str, sep: str) -> list[str]:
    """``text`` split at ``sep`` characters outside brackets and quotes."""
    out, depth, cur, quote = [], 0, [], ""
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth -= 1
        elif ch == sep and depth == 0:
            out.append("".join(cur))
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur))
    return out


def signatures(text: str) -> list[tuple[str, str, list[str]]]:
    """(module, name, parameter names shown) of every signature in the python blocks of ``text``."""
    found = []
    for block in BLOCK.findall(text):
        lines = block.splitlines()
        header = re.fullmatch(r"# (bulletdrive(?:\.\w+)*)", lines[0].strip()) if lines else None
        assert header, f"python block without a '# bulletdrive.MODULE' first line: {lines[:1]}"
        for line in lines[1:]:
            if not line or line[0] in " #":
                continue
            for part in _split_top(line, ";"):
                part = part.strip()
                m = SIGNATURE.match(part)
                if not m:
                    continue
                depth, end = 0, None
                for i in range(m.end() - 1, len(part)):
                    depth += {"(": 1, ")": -1}.get(part[i], 0)
                    if depth == 0:
                        end = i
                        break
                assert end is not None, f"unbalanced parentheses: {part}"
                params = []
                for p in _split_top(part[m.end():end], ","):
                    p = p.strip().lstrip("*")
                    if not p or p in ("...", "/"):
                        continue
                    params.append(re.split(r"[=:]", p, maxsplit=1)[0].strip())
                found.append((header.group(1), m.group(1), params))
    return found


def dotted_names(text: str) -> set[str]:
    return set(DOTTED.findall(text))


@pytest.mark.parametrize("doc", ["architecture.md", "design.md"])
def test_dotted_names_resolve(doc: str) -> None:
    names = dotted_names((DOCS / doc).read_text(encoding="utf-8"))
    missing = []
    for name in sorted(names):
        try:
            resolve(name)
        except (ImportError, AttributeError) as e:
            missing.append(f"{name} ({type(e).__name__}: {e})")
    assert not missing, f"docs/{doc} names objects that do not exist: {missing}"


def test_architecture_signatures_exist() -> None:
    sigs = signatures((DOCS / "architecture.md").read_text(encoding="utf-8"))
    assert len(sigs) > 150  # the page shows the package's contracts, not a handful
    bad = []
    for module, name, params in sigs:
        try:
            obj = resolve(f"{module}.{name}")
        except (ImportError, AttributeError) as e:
            bad.append(f"{module}.{name}: {type(e).__name__}: {e}")
            continue
        target = obj.fget if isinstance(obj, property) else obj
        try:
            sig = inspect.signature(target)
        except (TypeError, ValueError):
            bad.append(f"{module}.{name}: no signature to check {params}")
            continue
        unknown = [p for p in params if p not in sig.parameters]
        if unknown:
            bad.append(f"{module}.{name}: no parameter(s) {unknown} in {sig}")
    assert not bad, "docs/architecture.md signatures that do not match the code:\n" + "\n".join(bad)


def test_the_checker_catches_drift() -> None:
    text = "```python\n# bulletdrive.io\natomic_output(path, nonsense=1); write_json(path, obj)\n```\n"
    assert signatures(text) == [("bulletdrive.io", "atomic_output", ["path", "nonsense"]),
                                ("bulletdrive.io", "write_json", ["path", "obj"])]
    sig = inspect.signature(resolve("bulletdrive.io.atomic_output"))
    assert "nonsense" not in sig.parameters
    with pytest.raises(AttributeError):
        resolve("bulletdrive.io.no_such_function")
    assert dotted_names("see `bulletdrive.io.write_json(...)` and `bulletdrive.x`") == {
        "bulletdrive.io.write_json", "bulletdrive.x"}


def test_design_section_references_exist() -> None:
    design = (DOCS / "design.md").read_text(encoding="utf-8")
    sections = {int(n) for n in re.findall(r"^## (\d+)\. ", design, re.M)}
    assert sections, "docs/design.md has no numbered sections"
    cited = {}
    for path in sorted((ROOT / "bulletdrive").rglob("*")):
        if path.suffix in (".py", ".toml"):
            for n in re.findall(r"design §(\d+)", path.read_text(encoding="utf-8")):
                cited.setdefault(int(n), str(path.relative_to(ROOT)))
    for doc in ("architecture.md", "formats.md"):
        for n in re.findall(r"design §(\d+)", (DOCS / doc).read_text(encoding="utf-8"), flags=re.I):
            cited.setdefault(int(n), f"docs/{doc}")
    assert cited, "no design § reference found (the scan is broken)"
    dangling = {n: where for n, where in cited.items() if n not in sections}
    assert not dangling, f"design § references to sections docs/design.md lacks: {dangling}"
