#!/usr/bin/env python3
"""Import circles between the modules of each crate of the workspace.

    tools/module-cycles.py [WORKSPACE]      # default: the repository this script lives in

Crates: the root package (src/lib.rs and src/main.rs are two crates, plus src/bin/*.rs) and
crates/*/src. Within a crate, every module with children is one graph: its child modules are the
nodes (for the crate root, the top-level modules src/x.rs or src/x/). An edge a -> b is a
`use crate::…`, `use super::…`, `crate::…` or `super::…` path (or a bare path naming a child
module) in a's files that resolves to b or below; a name re-exported with `pub use b::Name`
counts as b. References between a module and its own ancestors are no edges, comments and string
literals are ignored. Every strongly connected component of more than one module is printed with
one example per edge (file:line). Exit 1 if there is one, 2 on unreadable input, 0 otherwise.
Python 3.11, standard library only.
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

@dataclass
class Crate:
    name: str
    src: Path
    root_file: Path
    # every file of the crate with its module path (`[]` for the crate root)
    files: list[tuple[Path, list[str]]] = field(default_factory=list)
    # every module path, from files and inline `mod x { … }` blocks
    modules: set[tuple[str, ...]] = field(default_factory=set)
    # module path -> {name: child module} for `pub use child::…name` re-exports
    reexports: dict[tuple[str, ...], dict[str, str]] = field(default_factory=dict)


class InputError(Exception):
    pass


def strip(text: str) -> str:
    """Comments and the contents of string/char literals replaced by spaces (newlines kept)."""
    out = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            out.append(" " * (j - i))
            i = j
        elif text.startswith("/*", i):
            depth, j = 1, i + 2
            while j < n and depth:
                if text.startswith("/*", j):
                    depth, j = depth + 1, j + 2
                elif text.startswith("*/", j):
                    depth, j = depth - 1, j + 2
                else:
                    j += 1
            out.append(re.sub(r"[^\n]", " ", text[i:j]))
            i = j
        elif c == "r" and re.match(r'r#*"', text[i:i + 300]) and not (i and (text[i - 1].isalnum() or text[i - 1] == "_")):
            hashes = re.match(r"r(#*)\"", text[i:]).group(1)
            end = text.find('"' + hashes, i + 2 + len(hashes))
            j = n if end < 0 else end + 1 + len(hashes)
            out.append(re.sub(r"[^\n]", " ", text[i:j]))
            i = j
        elif c == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == "\\" else 1
            j = min(j + 1, n)
            out.append('"' + re.sub(r"[^\n]", " ", text[i + 1:j - 1]) + '"')
            i = j
        elif c == "'":
            # a char literal ('a', '\n', '\u{..}') but not a lifetime ('a)
            m = re.match(r"'(\\u\{[0-9a-fA-F]+\}|\\.|[^\\'])'", text[i:i + 12])
            if m:
                out.append(" " * len(m.group(0)))
                i += len(m.group(0))
            else:
                out.append(c)
                i += 1
        else:
            out.append(c)
            i += 1
    return "".join(out)


MOD_DECL = re.compile(r"(?:#\[[^\]]*\]\s*)*(?:pub(?:\([^)]*\))?\s+)?mod\s+(\w+)\s*([;{])")


def child_dir(file: Path) -> Path:
    if file.name in ("mod.rs", "lib.rs", "main.rs"):
        return file.parent
    return file.parent / file.stem


def inline_mods(code: str) -> list[tuple[int, int, str]]:
    """(start, end, name) of every inline `mod name { … }` block, by brace matching."""
    spans = []
    for m in MOD_DECL.finditer(code):
        if m.group(2) != "{":
            continue
        depth, j = 1, m.end()
        while j < len(code) and depth:
            if code[j] == "{":
                depth += 1
            elif code[j] == "}":
                depth -= 1
            j += 1
        spans.append((m.end(), j, m.group(1)))
    return spans


def discover(crate: Crate) -> None:
    seen: set[Path] = set()

    def visit(file: Path, modpath: list[str]) -> None:
        if file in seen:
            return
        seen.add(file)
        try:
            raw = file.read_text(encoding="utf-8")
        except OSError as e:
            raise InputError(f"cannot read {file}: {e.strerror}") from e
        code = strip(raw)
        crate.files.append((file, modpath))
        spans = inline_mods(code)
        for m in MOD_DECL.finditer(code):
            if m.group(2) != ";":
                continue
            name = m.group(1)
            inner = [s[2] for s in spans if s[0] <= m.start() < s[1]]
            # `#[path = "…"]` (the string is blanked in `code`, not in `raw`): relative to this file's folder
            attr = re.search(r'#\[\s*path\s*=\s*"([^"]*)"\s*\]', raw[m.start():m.end()])
            if attr:
                cand = file.parent / attr.group(1)
                if not cand.is_file():
                    raise InputError(f"{file}: `#[path]` of `mod {name};` names no file {cand}")
                visit(cand.resolve(), modpath + inner + [name])
                continue
            base = child_dir(file).joinpath(*inner)
            for cand in (base / f"{name}.rs", base / name / "mod.rs"):
                if cand.is_file():
                    visit(cand, modpath + inner + [name])
                    break
            else:
                raise InputError(f"{file}: `mod {name};` has no file {base / (name + '.rs')} or {base / name / 'mod.rs'}")

    visit(crate.root_file, [])
    crate.modules.add(())
    for file, modpath in crate.files:
        code = strip(file.read_text(encoding="utf-8"))
        spans = inline_mods(code)
        for a, _, name in spans:
            inner = [t[2] for t in sorted(spans) if t[0] < a <= t[1]]
            crate.modules.add(tuple(modpath + inner + [name]))
        crate.modules.add(tuple(modpath))
        for m in re.finditer(r"\bpub(?:\([^)]*\))?\s+use\s+([^;]+);", code):
            here = modpath + [t[2] for t in sorted(spans) if t[0] <= m.start() < t[1]]
            tree = re.sub(r"\s*::\s*", "::", re.sub(r"\s+", " ", m.group(1))).strip()
            tree = tree.removeprefix("self::")
            head = tree.split("::", 1)[0]
            if head.startswith("{") or len(tree) == len(head):
                continue
            for leaf in use_leaves(tree):
                crate.reexports.setdefault(tuple(here), {})[leaf] = head
    # a re-export must name a child module
    for here, names in crate.reexports.items():
        for leaf, head in list(names.items()):
            if here + (head,) not in crate.modules:
                del names[leaf]


def split_group(inner: str) -> list[str]:
    parts, depth, cur = [], 0, ""
    for ch in inner + ",":
        if ch == "," and depth == 0:
            if cur.strip():
                parts.append(cur.strip())
            cur = ""
            continue
        depth += ch == "{"
        depth -= ch == "}"
        cur += ch
    return parts


def use_leaves(tree: str) -> list[str]:
    """The names a use tree brings into scope (last segments, or their `as` renames)."""
    if "{" in tree:
        inner = tree[tree.index("{") + 1: tree.rfind("}")]
        return [leaf for part in split_group(inner) for leaf in use_leaves(part)]
    if " as " in tree:
        return [tree.rsplit(" as ", 1)[1].strip()]
    last = tree.rsplit("::", 1)[-1]
    return [last] if last not in ("self", "*") else []


def use_heads(tree: str) -> list[str]:
    """First segments of a use tree (the part after `crate::`, or after the `super::`s)."""
    tree = tree.strip()
    if tree.startswith("{"):
        return [h for part in split_group(tree[1: tree.rfind("}")]) for h in use_heads(part)]
    m = re.match(r"(\w+)", tree)
    return [m.group(1)] if m else []


def expand(tree: str) -> list[list[str]]:
    """Every path a use tree names: `a::{b, c::{self, D}}` -> [a, b], [a, c], [a, c, D]."""
    tree = tree.strip()
    if " as " in tree and "{" not in tree:
        tree = tree.split(" as ", 1)[0].strip()
    if "{" not in tree:
        segs = [x for x in tree.split("::") if x]
        while segs and segs[-1] in ("self", "*"):
            segs.pop()
        return [segs]
    pre = tree[: tree.index("{")]
    prefix = [x for x in pre.split("::") if x]
    inner = tree[tree.index("{") + 1: tree.rfind("}")]
    out = []
    for part in split_group(inner):
        for sub in expand(part):
            out.append(prefix + sub)
    return out or [prefix]


@dataclass
class Edge:
    file: Path
    line: int
    text: str


Level = tuple[str, ...]


def scan(crate: Crate) -> dict[Level, dict[tuple[str, str], Edge]]:
    """Per parent module (() is the crate root): edges between its child modules."""
    edges: dict[Level, dict[tuple[str, str], Edge]] = {}

    def add(here: list[str], target: list[str], file: Path, code: str, pos: int, raw: list[str]) -> None:
        k = 0
        while k < len(here) and k < len(target) and here[k] == target[k]:
            k += 1
        if k >= len(here) or k >= len(target):
            return  # a module and its own ancestor or descendant
        level = edges.setdefault(tuple(here[:k]), {})
        key = (here[k], target[k])
        if key not in level:
            line = code.count("\n", 0, pos) + 1
            level[key] = Edge(file, line, raw[line - 1].strip())

    def walk(base: list[str], segs: list[str]) -> list[str] | None:
        """The deepest module a path reaches from `base`, following `pub use child::Name`."""
        path = list(base)
        for s in segs:
            if tuple(path + [s]) in crate.modules:
                path.append(s)
            elif s in crate.reexports.get(tuple(path), {}):
                path.append(crate.reexports[tuple(path)][s])
            else:
                break
        return path

    def resolve(here: list[str], segs: list[str]) -> list[str] | None:
        if not segs:
            return None
        if segs[0] == "crate":
            return walk([], segs[1:])
        if segs[0] == "super":
            path = list(here)
            while segs and segs[0] == "super":
                if not path:
                    return None
                path, segs = path[:-1], segs[1:]
            return walk(path, segs)
        if segs[0] == "self":
            return walk(here, segs[1:])
        if tuple(here + [segs[0]]) in crate.modules:
            return walk(here, segs)  # a child module named directly
        return None

    for file, modpath in crate.files:
        raw_text = file.read_text(encoding="utf-8")
        raw = raw_text.split("\n")
        code = strip(raw_text)
        spans = inline_mods(code)

        def path_at(pos: int) -> list[str]:
            return modpath + [s[2] for s in sorted(spans) if s[0] <= pos < s[1]]

        used: list[tuple[int, int]] = []
        for m in re.finditer(r"\buse\s+([^;]+);", code):
            used.append((m.start(), m.end()))
            tree = re.sub(r"\s*::\s*", "::", re.sub(r"\s+", " ", m.group(1))).strip()
            tree = tree.removeprefix("::")
            here = path_at(m.start())
            for segs in expand(tree):
                t = resolve(here, segs)
                if t is not None:
                    add(here, t, file, code, m.start(), raw)
        # paths in expressions, types and attributes, outside use statements
        for m in re.finditer(r"(?<![\w:$])((?:\w+::)+)", code):
            if any(a <= m.start() < b for a, b in used):
                continue
            segs = [x for x in m.group(1).split("::") if x]
            here = path_at(m.start())
            t = resolve(here, segs)
            if t is not None:
                add(here, t, file, code, m.start(), raw)
    return edges


def sccs(nodes: list[str], adj: dict[str, list[str]]) -> list[list[str]]:
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def strong(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in adj.get(v, []):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            out.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in nodes:
        if v not in index:
            strong(v)
    return out


def package_name(manifest: Path) -> str:
    try:
        text = manifest.read_text(encoding="utf-8")
    except OSError:
        return manifest.parent.name
    m = re.search(r"^\[package\][^\[]*?^name\s*=\s*\"([^\"]+)\"", text, re.M | re.S)
    return m.group(1) if m else manifest.parent.name


def crates_of(ws: Path) -> list[Crate]:
    out = []
    pkgs = [ws] + sorted(p for p in (ws / "crates").glob("*") if (p / "src").is_dir())
    for pkg in pkgs:
        src = pkg / "src"
        if not src.is_dir():
            continue
        name = package_name(pkg / "Cargo.toml")
        for root, kind in ((src / "lib.rs", "lib"), (src / "main.rs", "bin")):
            if root.is_file():
                out.append(Crate(f"{name} ({kind})", src, root))
        for b in sorted((src / "bin").glob("*.rs")) if (src / "bin").is_dir() else []:
            out.append(Crate(f"{name} (bin {b.stem})", src, b))
    return out


def main(argv: list[str]) -> int:
    ws = Path(argv[1]) if len(argv) > 1 else Path(__file__).resolve().parent.parent
    crates = crates_of(ws)
    if not crates:
        print(f"module-cycles: no crate under {ws} (src/lib.rs, src/main.rs or crates/*/src)", file=sys.stderr)
        return 2
    found = 0
    for crate in crates:
        try:
            discover(crate)
            edges = scan(crate)
        except (InputError, UnicodeDecodeError) as e:
            print(f"module-cycles: {crate.name}: {e}", file=sys.stderr)
            return 2
        for level in sorted(edges):
            level_edges = edges[level]
            adj: dict[str, list[str]] = {}
            for a, b in sorted(level_edges):
                adj.setdefault(a, []).append(b)
            for comp in sccs(sorted(adj), adj):
                if len(comp) < 2:
                    continue
                found += 1
                members = set(comp)
                where = "::".join(("crate",) + level)
                print(f"{crate.name}: circle between the modules of {where}: {', '.join(comp)}")
                for (a, b), e in sorted(level_edges.items()):
                    if a in members and b in members:
                        rel = e.file.relative_to(ws) if e.file.is_relative_to(ws) else e.file
                        print(f"  {a} -> {b}   {rel}:{e.line}: {e.text}")
    if found:
        print(f"module-cycles: {found} circle{'s' if found > 1 else ''} between modules")
        return 1
    print(f"module-cycles: no circle in {len(crates)} crate{'s' if len(crates) > 1 else ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
