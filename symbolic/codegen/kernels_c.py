"""One kernels file per model: the kernels that several group files call, written once.

CasADi's code generator writes every Function a C file calls into that file as a static
function, so a kernel called from several groups (a URDF arm's psi_jac, its EKF's propagate
and correct, M, N …) was written, and compiled, once per group: 5.7 of Panda's 12.0 MB of C
were such copies. Here each kernel that two or more groups call is written once into
``kernels.c`` (exported as ``itogen_<model>_k_<kernel>``), and in each group's file the body
of its static copy becomes a call to it; the statics only that copy called are removed. The
work a kernel needs is the same Function's either way, so the callers' work arrays fit.
"""

from __future__ import annotations

import re
from collections import Counter

import casadi as ca

#: The file the shared kernels go to (with its header).
KERNELS = "kernels"
#: A function CasADi writes: its signature comment, its definition, its body to a lone "}".
_STATIC = re.compile(
    r"^/\* (?P<name>\w+):\([^\n]*\*/\n"
    r"static int (?P<c>casadi_f\d+)\(const casadi_real\*\* arg, casadi_real\*\* res, "
    r"casadi_int\* iw, casadi_real\* w, int mem\) \{\n(?P<body>.*?)^\}\n", re.M | re.S)
_ANY_STATIC = re.compile(r"^(?:/\* \w+:\([^\n]*\*/\n)?static int (?P<c>casadi_f\d+)\("
                         r"[^\n]*\{\n.*?^\}\n", re.M | re.S)
_SPARSITY = re.compile(r"^static const casadi_int (?P<c>casadi_s\d+)\[\d+\] = \{[^\n]*\};\n",
                       re.M)


def shared_kernels(groups: dict) -> dict[str, ca.Function]:
    """The Functions that compiled functions of two or more groups call, by name."""
    callers: dict[str, set[str]] = {}
    found: dict[str, ca.Function] = {}
    for group, entries in groups.items():
        for entry in entries:
            if not entry.compiled:
                continue
            for fn in entry.fn.find_functions():
                if fn.is_a("SXFunction"):
                    found.setdefault(fn.name(), fn)
                    callers.setdefault(fn.name(), set()).add(group)
    return {name: found[name] for name in sorted(found) if len(callers[name]) >= 2}


def write_kernels(kernels: dict[str, ca.Function], out, prefix: str, finish) -> None:
    """``out/kernels.c`` and ``.h``: each kernel exported as ``prefix + name``
    (``finish(text, names, prefix)``: the generated text as the folder keeps it)."""
    cg = ca.CodeGenerator(f"{KERNELS}.c", {"with_header": True, "prefix": prefix + KERNELS})
    for fn in kernels.values():
        cg.add(fn)
    cg.generate(str(out) + "/")
    for suffix in (".c", ".h"):
        path = out / f"{KERNELS}{suffix}"
        path.write_text(finish(path.read_text(), list(kernels), prefix))


def call_shared(source: str, names, prefix: str) -> str:
    """``source`` (a group's C) with the body of each static copy of a kernel in ``names``
    replaced by a call to ``prefix + name`` in kernels.c, the statics nothing calls any more
    removed, and kernels.h included."""
    names = set(names)

    def replace(m):
        if m["name"] not in names:
            return m[0]
        head = m[0][:m.start("body") - m.start()]
        return f"{head}  return {prefix}{m['name']}(arg, res, iw, w, mem);\n}}\n"

    changed = _STATIC.sub(replace, source)
    if changed == source:
        return source
    while True:                                  # what only a replaced body called
        # Each identifier's calls and mentions, counted in one pass over the text (a search
        # per static took 4.3 s of the Panda's 21 s generate).
        calls = Counter(re.findall(r"\b(\w+)\(", changed))
        words = Counter(re.findall(r"\w+", changed))
        unused = [m for m in _ANY_STATIC.finditer(changed) if calls[m["c"]] == 1]
        unused += [m for m in _SPARSITY.finditer(changed) if words[m["c"]] == 1]
        if not unused:
            break
        for m in sorted(unused, key=lambda m: m.start(), reverse=True):
            changed = changed[:m.start()] + changed[m.end():]
    marker = "/* Add prefix to internal symbols */"
    return changed.replace(marker, f'#include "{KERNELS}.h"\n\n{marker}', 1)
