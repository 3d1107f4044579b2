#!/usr/bin/env python3
"""Fails when a crate of the workspace has a file-level import cycle: file A names an item of file B
(`crate::`, `super::` or `self::` paths, in `use` or in code) and B, directly or through others, names one
of A's. A path to an item that a module re-exports (`pub use sub::Item`) counts as a dependency on the file
that defines it, as the compiler resolves it. Comments and string literals are ignored; a module's own
`tests` submodule is left out (tests may use everything).

usage: scripts/check-import-cycles.py [CRATE_DIR...]   (a package directory with src/, or a binary's own
       source directory such as bus/src/bin/bus; none: every package of the repository but vendor/ and
       their binaries' directories; --self-test checks the checker)
"""
import os
import re
import sys

COMMENT = re.compile(r"//[^\n]*|/\*.*?\*/", re.S)
STRING = re.compile(r'"(?:\\.|[^"\\])*"')
INLINE_TESTS = re.compile(r"#\[cfg\(test\)\]\s*mod\s+tests\s*\{.*", re.S)
PATH = re.compile(r"\b(crate|super|self)((?:::[A-Za-z_][A-Za-z0-9_]*)+)(::\{[^;]*?\})?")
REEXPORT = re.compile(r"\bpub(?:\([a-z]+\))?\s+use\s+([^;]+);")


def modules(src):
    """Module path (tuple) -> file, for one crate's src/ (binaries in src/bin/ are crates of their own)."""
    files = {}
    for directory, _, names in os.walk(src):
        for name in names:
            if not name.endswith(".rs"):
                continue
            path = os.path.join(directory, name)
            parts = tuple(os.path.relpath(path, src)[:-3].split(os.sep))
            if parts[0] == "bin" and os.path.basename(src) == "src":
                continue
            if parts[-1] in ("mod", "lib", "main"):
                parts = parts[:-1]
            if parts and parts[-1] == "tests":
                continue
            files[parts] = path
    return files


def code(path):
    text = open(path, encoding="utf-8").read()
    text = INLINE_TESTS.sub("", COMMENT.sub("", text))
    return STRING.sub('""', text)


def expand(head, group):
    """`a::b` with `::{c, d::e}` -> [a::b::c, a::b::d::e] (one level of braces, enough for our code)."""
    if not group:
        return [head]
    inner = group[3:-1]
    return [head + "::" + item.strip().split(" as ")[0] for item in inner.split(",") if item.strip()]


def absolute(module, base, rest):
    start = {"crate": (), "self": module, "super": module[:-1]}[base]
    return start + tuple(p for p in rest.split("::") if p and p != "{")


def main(crates):
    found = []
    for crate in crates:
        src = os.path.join(crate, "src")
        files = modules(src if os.path.isdir(src) else crate)
        texts = {m: code(p) for m, p in files.items()}
        # Re-exports: module -> item name -> the module path it comes from.
        reexports = {}
        for module, text in texts.items():
            for match in REEXPORT.finditer(text):
                spec = match.group(1).strip()
                head, _, group = spec.partition("::{")
                items = [spec] if not group else [head + "::" + i.strip() for i in group.rstrip("}").split(",")]
                for item in items:
                    item = item.split(" as ")[0].strip()
                    parts = item.split("::")
                    if parts[0] in ("crate", "self", "super"):
                        target = absolute(module, parts[0], "::".join(parts[1:]))
                    else:
                        target = module + tuple(parts)
                    reexports.setdefault(module, {})[parts[-1]] = target

        def resolve(path, depth=0):
            """The file (module path) that defines what `path` names."""
            best, i = (), 0
            for i in range(1, len(path) + 1):
                if path[:i] in files:
                    best = path[:i]
                else:
                    break
            rest = path[len(best):]
            if rest and depth < 8 and rest[0] in reexports.get(best, {}):
                return resolve(reexports[best][rest[0]] + rest[1:], depth + 1)
            return best

        graph = {}
        for module, text in texts.items():
            deps = set()
            for match in PATH.finditer(text):
                for full in expand(match.group(2), match.group(3)):
                    target = resolve(absolute(module, match.group(1), full))
                    if target != module and target in files:
                        deps.add(target)
            graph[module] = deps
        for cycle in strongly_connected(graph):
            found.append((crate, sorted(files[m] for m in cycle)))
    for crate, cycle in found:
        print(f"import cycle in {crate}: " + " <-> ".join(cycle))
    return 1 if found else 0


def strongly_connected(graph):
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(component)

    sys.setrecursionlimit(10000)
    for v in list(graph):
        if v not in index:
            visit(v)
    return out


def self_test():
    """A crate whose a.rs and b.rs name each other's items, and one where b only names a re-export of a's
    parent: the first is a cycle, the second is not."""
    import tempfile

    with tempfile.TemporaryDirectory() as root:
        src = os.path.join(root, "src")
        os.makedirs(os.path.join(src, "m"))
        files = {
            "lib.rs": "mod m;\n",
            "m/mod.rs": "mod a;\nmod b;\npub use a::A;\n",
            "m/a.rs": "use super::b::B; // crate::m::b in a comment does not count\npub struct A;\n",
            "m/b.rs": "use crate::m::a::A;\npub struct B;\n",
        }
        for name, text in files.items():
            open(os.path.join(src, name), "w").write(text)
        assert main([root]) == 1, "a two-file cycle was not found"
        open(os.path.join(src, "m/a.rs"), "w").write("pub struct A;\n")
        open(os.path.join(src, "m/b.rs"), "w").write('use crate::m::A;\nconst S: &str = "crate::m::b";\n')
        assert main([root]) == 0, "a re-export was not followed to its file"
    print("check-import-cycles: self-test passed")
    return 0


def every_crate(root):
    """The repository's packages (vendored third-party code aside) and their multi-file binaries."""
    crates = []
    for directory, subdirs, names in os.walk(root):
        subdirs[:] = [d for d in subdirs if not d.startswith(".") and d not in ("target", "vendor")]
        if "Cargo.toml" in names and os.path.isdir(os.path.join(directory, "src")):
            crates.append(directory)
            bins = os.path.join(directory, "src", "bin")
            if os.path.isdir(bins):
                crates += [os.path.join(bins, b) for b in sorted(os.listdir(bins)) if os.path.isdir(os.path.join(bins, b))]
    return crates


if __name__ == "__main__":
    if sys.argv[1:] == ["--self-test"]:
        sys.exit(self_test())
    crates = sys.argv[1:] or every_crate(os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
    status = main(crates)
    if status == 0:
        print(f"check-import-cycles: no file-level import cycle in {len(crates)} crates")
    sys.exit(status)
