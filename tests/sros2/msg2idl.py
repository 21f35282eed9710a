#!/usr/bin/env python3
"""Turn ROS 2 .msg files into OMG IDL in the ROS 2 DDS naming convention.

Usage: msg2idl.py OUT_DIR ROOT [ROOT ...] [--package PKG ...]

Every ROOT is searched for message packages, i.e. folders ROOT/<pkg>/msg/*.msg (the
repository passes msgs/ and msgs/reference/). One IDL file, OUT_DIR/<pkg>.idl, is written
per package: all its messages, in the form rmw_cyclonedds / rmw_fastrtps put on the wire:

    module <pkg> { module msg { module dds_ {
      @final struct <Name>_ { ... };
    }; }; };

so the DDS type name is "<pkg>::msg::dds_::<Name>_", encoded as plain (final) CDR. With
--package only the named packages and the packages they depend on are written; without it,
every package found. A file is rewritten only when its text changes (so make-like "newer
than" checks downstream stay quiet).

Mapping (as rosidl_generator_dds_idl does it): bool -> boolean, byte -> octet, char and
uint8 -> uint8, int8 -> int8, int16/uint16/.. -> int16/uint16/.., float32 -> float,
float64 -> double, string -> string, string<=N -> string<N>, T[] -> sequence<T>,
T[<=N] -> sequence<T, N>, T[N] -> an array; Pkg/Name (or Name of the same package, or
Header for std_msgs/Header) -> pkg::msg::dds_::Name_. Comments, default values and constants
(NAME=value) are skipped. A message without fields gets rosidl's
"uint8 structure_needs_at_least_one_member".

Standard library only (Python 3.8+).
"""

import os
import re
import sys

PRIMITIVES = {
    "bool": "boolean",
    "byte": "octet",
    "char": "uint8",
    "int8": "int8",
    "uint8": "uint8",
    "int16": "int16",
    "uint16": "uint16",
    "int32": "int32",
    "uint32": "uint32",
    "int64": "int64",
    "uint64": "uint64",
    "float32": "float",
    "float64": "double",
}

# Field names that are IDL keywords get a trailing underscore (as rosidl does).
IDL_KEYWORDS = {
    "abstract", "any", "alias", "attribute", "bitfield", "bitmask", "bitset", "boolean",
    "case", "char", "component", "connector", "const", "consumes", "context", "custom",
    "default", "double", "exception", "emits", "enum", "eventtype", "factory", "false",
    "finder", "fixed", "float", "getraises", "getter", "home", "import", "in", "inout",
    "interface", "local", "long", "manages", "map", "mirrorport", "module", "multiple",
    "native", "object", "octet", "oneway", "out", "primarykey", "private", "port",
    "porttype", "provides", "public", "publishes", "raises", "readonly", "setraises",
    "setter", "sequence", "short", "string", "struct", "supports", "switch", "true",
    "truncatable", "typedef", "typeid", "typename", "typeprefix", "unsigned", "union",
    "uses", "valuebase", "valuetype", "void", "wchar", "wstring", "int8", "uint8",
    "int16", "int32", "int64", "uint16", "uint32", "uint64",
}

FIELD_RE = re.compile(
    r"^(?P<type>[A-Za-z][A-Za-z0-9_]*(?:/[A-Za-z][A-Za-z0-9_]*)?)"
    r"(?P<strbound><=\d+)?"
    r"(?P<array>\[(?:<=)?\d*\])?"
    r"\s+(?P<name>[A-Za-z][A-Za-z0-9_]*)"
    r"(?P<rest>.*)$"
)


class MsgError(Exception):
    pass


def strip_comment(line):
    """Drop a '#' comment that is not inside a quoted default value."""
    quote = None
    for i, c in enumerate(line):
        if quote:
            if c == quote:
                quote = None
        elif c in "\"'":
            quote = c
        elif c == "#":
            return line[:i]
    return line


def parse_msg(pkg, path):
    """Return the list of (idl_type, name, array_suffix, dep_pkg_or_None, dep_name) fields."""
    fields = []
    with open(path, encoding="utf-8") as f:
        for lineno, raw in enumerate(f, 1):
            line = strip_comment(raw).strip()
            if not line:
                continue
            m = FIELD_RE.match(line)
            if not m:
                raise MsgError(f"{path}:{lineno}: cannot parse {raw.rstrip()!r}")
            rest = m.group("rest").strip()
            if rest.startswith("="):
                continue  # a constant
            base, name = m.group("type"), m.group("name")
            dep = None
            if m.group("strbound") and base not in ("string", "wstring"):
                raise MsgError(f"{path}:{lineno}: only strings take a <=N bound")
            if base in ("string", "wstring"):
                idl = base
                if m.group("strbound"):
                    idl += "<%s>" % m.group("strbound")[2:]
            elif base in PRIMITIVES:
                idl = PRIMITIVES[base]
            else:
                if "/" in base:
                    dpkg, dname = base.split("/")
                elif base == "Header":
                    dpkg, dname = "std_msgs", "Header"
                else:
                    dpkg, dname = pkg, base
                dep = (dpkg, dname)
                idl = f"{dpkg}::msg::dds_::{dname}_"
            suffix = ""
            arr = m.group("array")
            if arr:
                inner = arr[1:-1]
                if inner == "":
                    idl = f"sequence<{idl}>"
                elif inner.startswith("<="):
                    idl = f"sequence<{idl}, {inner[2:]}>"
                else:
                    suffix = f"[{inner}]"
            if name in IDL_KEYWORDS:
                name += "_"
            fields.append((idl, name, suffix, dep))
    return fields


def find_packages(roots):
    pkgs = {}
    for root in roots:
        if not os.path.isdir(root):
            raise MsgError(f"{root}: not a directory")
        for pkg in sorted(os.listdir(root)):
            mdir = os.path.join(root, pkg, "msg")
            if not os.path.isdir(mdir):
                continue
            msgs = sorted(f[:-4] for f in os.listdir(mdir) if f.endswith(".msg"))
            if not msgs:
                continue
            if pkg in pkgs:
                raise MsgError(f"package {pkg} found twice ({pkgs[pkg][0]} and {mdir})")
            pkgs[pkg] = (mdir, msgs)
    return pkgs


def package_idl(pkg, mdir, names, parsed):
    """The IDL text of one package; messages ordered so that local types come first."""
    order, state = [], {}

    def visit(n, chain):
        if state.get(n) == "done":
            return
        if state.get(n) == "busy":
            raise MsgError(f"{pkg}: recursive message types: {' -> '.join(chain + [n])}")
        state[n] = "busy"
        for _, _, _, dep in parsed[(pkg, n)]:
            if dep and dep[0] == pkg:
                visit(dep[1], chain + [n])
        state[n] = "done"
        order.append(n)

    for n in names:
        visit(n, [])
    deps = sorted({d[0] for n in names for *_, d in parsed[(pkg, n)] if d and d[0] != pkg})
    guard = f"__{pkg}_idl__"
    out = [
        f"// Generated by tests/sros2/msg2idl.py from {pkg}/msg/*.msg. Do not edit.",
        f"#ifndef {guard}",
        f"#define {guard}",
    ]
    out += [f'#include "{d}.idl"' for d in deps]
    out += [f"module {pkg} {{ module msg {{ module dds_ {{", ""]
    for n in order:
        out.append("@final")
        out.append(f"struct {n}_ {{")
        fields = parsed[(pkg, n)]
        if not fields:
            fields = [("uint8", "structure_needs_at_least_one_member", "", None)]
        for idl, name, suffix, _ in fields:
            out.append(f"  {idl} {name}{suffix};")
        out.append("};")
        out.append("")
    out += ["}; }; };  // module " + pkg, f"#endif  // {guard}", ""]
    return "\n".join(out), deps


def main(argv):
    args, wanted = [], None
    it = iter(argv[1:])
    for a in it:
        if a == "--package":
            wanted = (wanted or []) + [next(it, "")]
        elif a.startswith("-"):
            raise MsgError(f"unknown option {a}\n{__doc__}")
        else:
            args.append(a)
    if len(args) < 2:
        raise MsgError("usage: msg2idl.py OUT_DIR ROOT [ROOT ...] [--package PKG ...]")
    out_dir, roots = args[0], args[1:]
    pkgs = find_packages(roots)
    parsed = {}
    for pkg, (mdir, names) in pkgs.items():
        for n in names:
            parsed[(pkg, n)] = parse_msg(pkg, os.path.join(mdir, n + ".msg"))
    for (pkg, n), fields in parsed.items():
        for *_, dep in fields:
            if dep and dep not in parsed:
                raise MsgError(f"{pkg}/msg/{n}.msg: unknown type {dep[0]}/{dep[1]}")

    texts = {}
    todo = list(wanted) if wanted is not None else sorted(pkgs)
    while todo:
        pkg = todo.pop()
        if pkg in texts:
            continue
        if pkg not in pkgs:
            raise MsgError(f"no message package {pkg} under {' '.join(roots)}")
        texts[pkg], deps = package_idl(pkg, *pkgs[pkg], parsed)
        todo += deps

    os.makedirs(out_dir, exist_ok=True)
    for pkg in sorted(texts):
        path = os.path.join(out_dir, pkg + ".idl")
        try:
            with open(path, encoding="utf-8") as f:
                same = f.read() == texts[pkg]
        except FileNotFoundError:
            same = False
        if not same:
            with open(path, "w", encoding="utf-8") as f:
                f.write(texts[pkg])
        print(path)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main(sys.argv))
    except MsgError as e:
        print(f"msg2idl: {e}", file=sys.stderr)
        sys.exit(1)
