"""`vsgl-cl bench kernels`: the throughput of every device stage and the performance ratios of
EVALUATION.md ("Performance"), all measured in one run on one device.

Stages (pipeline code, pipeline launches, profiled): the moment pyramid (texels/s), VSGL
generation (VSGLs/s), VSGL shading and the VPL gather (pixel-light pairs/s), direct light
(pixel-light pairs/s); Embree ray casting (rays/s, wall clock). Ratios:

- ``shading_vs_fma_probe``: shading GFLOP/s / the GFLOP/s of the best FMA-bound probe shape
  (cl_kernels/bench_probe.cl: vector widths 1-16, 8 or 16 chains, fma() and plain a*b + c).
  Shading flops are counted from the kernel source by `count_ops`: one per arithmetic
  operator (+ - * /, unary minus, compound assignment, ?:) or built-in call, after
  constant folding, every branchless path counted; comparisons and logic are listed apart and
  not counted. The theoretical peak (cores x clock x lanes x 2 x FMA ports) is reported beside it.
- ``vsgl_vs_vpl_cost``: VSGL shading time / VPL gather time at equal light count.
- ``opencl_vs_numpy``: `numpy_shade` (vectorised numpy float32, the same math) time / OpenCL
  shading time, same inputs, same process.
- ``mip_vs_copy_bandwidth``: the mip reduction's bytes/s / a device copy kernel's bytes/s on the
  same number of bytes.
- ``embree_pipeline_vs_bare``: rays/s of the pipeline's ray-casting functions / bare embreex
  rays/s on the same rays and the same number of threads.

Also: linear fits of shading time against pixels and against VSGL count (R^2), the cost of
every built-in the hot loops call (ns per call and lane, and in FMA-equivalents), plain
arithmetic candidates for the slow ones (cost, accuracy, and sg_shading.cl rebuilt with them),
and a cost model of the shading loop (op counts x measured op costs).

Everything is measured with warm-up, >= 5 timed runs (3 for the slow numpy and what-if
comparisons in --quick) and medians; quantities that form a ratio are measured interleaved, run
by run, so a drift in the machine's load affects both alike."""
from __future__ import annotations

import copy as _copy
import datetime
import json
import math
import os
import platform
import re
import statistics
import time
import warnings
from collections import Counter
from concurrent.futures import ThreadPoolExecutor

import numpy as np

# ============================================================================== op counting
# A small C-expression parser over the preprocessed kernel sources: enough for the OpenCL C the
# shading headers use (declarations, assignments, calls, casts, vector literals, ?:, if/else).

_TOKEN = re.compile(r"""
    (?P<num>0[xX][0-9a-fA-F]*\.?[0-9a-fA-F]*(?:[pP][+-]?\d+)?[fFuUlL]*
           |(?:\d+\.\d*|\.\d+|\d+)(?:[eE][+-]?\d+)?[fFuUlL]*)
  | (?P<id>[A-Za-z_]\w*)
  | (?P<op><<=|>>=|->|\+\+|--|<<|>>|<=|>=|==|!=|&&|\|\||\+=|-=|\*=|/=|%=|&=|\|=|\^=|[-+*/%<>=!&|^~?:;,.(){}\[\]])
  | (?P<ws>\s+)
""", re.X)

# Named constants of OpenCL C (folded by the compiler like literals).
_CL_CONSTANTS = {"M_PI_F", "M_1_PI_F", "M_2_PI_F", "M_SQRT2_F", "M_SQRT1_2_F", "M_E_F", "M_LN2_F",
                 "M_LN10_F", "M_LOG2E_F", "M_PI_2_F", "M_PI_4_F", "M_2_SQRTPI_F", "FLT_MIN", "FLT_MAX",
                 "FLT_EPSILON", "INFINITY", "NAN", "MAXFLOAT", "HUGE_VALF", "INT_MAX", "INT_MIN", "true", "false"}
_BASE_TYPES = re.compile(r"(?:u?char|u?short|u?int|u?long|float|double|half|bool|void|size_t)(?:2|3|4|8|16)?$")
_QUALIFIERS = {"const", "__global", "global", "__local", "local", "__private", "private", "__constant", "constant",
               "unsigned", "signed", "struct", "volatile", "restrict", "inline", "static"}
_ARITH = ("+", "-", "*", "/", "neg", "?:")   # keys of a count that are flops (with the built-in calls)
_NOT_FLOPS = {"cmp", "logic", "int"}


class _Unsupported(ValueError):
    pass


def _strip_comments(src: str) -> str:
    src = re.sub(r"/\*.*?\*/", lambda m: "\n" * m.group(0).count("\n"), src, flags=re.S)
    return re.sub(r"//[^\n]*", "", src)


def _tokens(text: str) -> list[str]:
    out, pos = [], 0
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m:
            raise _Unsupported(f"cannot tokenize {text[pos:pos + 20]!r}")
        if m.lastgroup != "ws":
            out.append(m.group(0))
        pos = m.end()
    return out


def _pp_value(expr: str, macros: dict) -> bool:
    """Evaluate a #if expression with integer macros (undefined names are 0)."""
    expr = re.sub(r"defined\s*\(\s*(\w+)\s*\)|defined\s+(\w+)",
                  lambda m: "1" if (m.group(1) or m.group(2)) in macros else "0", expr)
    expr = re.sub(r"[A-Za-z_]\w*", lambda m: str(macros.get(m.group(0), 0)), expr)
    expr = expr.replace("&&", " and ").replace("||", " or ")
    expr = re.sub(r"!(?!=)", " not ", expr)
    return bool(eval(expr, {"__builtins__": {}}, {}))   # noqa: S307 - our own kernel headers


def preprocess(sources: list[str], defines: dict) -> tuple[str, dict]:
    """Conditional compilation of `sources` (in include order) with `defines`, as the OpenCL
    compiler sees them. Returns (active text without directives, object-like macros)."""
    macros = {k: v for k, v in defines.items()}
    kept = []
    for src in sources:
        src = _strip_comments(src).replace("\\\n", " ")
        stack = []   # (this branch active, some branch taken)
        for line in src.split("\n"):
            s = line.strip()
            active = all(a for a, _ in stack)
            if s.startswith("#"):
                d = s[1:].strip()
                word = d.split(None, 1)[0] if d else ""
                rest = d[len(word):].strip()
                if word in ("if", "ifdef", "ifndef"):
                    if word == "ifdef":
                        v = rest in macros
                    elif word == "ifndef":
                        v = rest not in macros
                    else:
                        v = active and _pp_value(rest, macros)
                    stack.append((v, v))
                elif word == "elif":
                    _, taken = stack[-1]
                    v = not taken and _pp_value(rest, macros)
                    stack[-1] = (v, taken or v)
                elif word == "else":
                    _, taken = stack[-1]
                    stack[-1] = (not taken, True)
                elif word == "endif":
                    stack.pop()
                elif word == "define" and active:
                    m = re.match(r"(\w+)(\()?\s*(.*)", rest)
                    if m and not m.group(2):
                        val = m.group(3).strip()
                        try:
                            macros[m.group(1)] = int(val, 0) if val else 1
                        except ValueError:
                            macros[m.group(1)] = val
                continue
            if active:
                kept.append(line)
    return "\n".join(kept), macros


class OpCounter:
    """Per-function operation counts of preprocessed OpenCL C (see the module docstring for the
    convention). `count(name)` is the cost of one call with everything it calls inlined;
    `loop_body(name)` the cost of one iteration of the (single) for loop in a kernel."""

    def __init__(self, text: str, macros: dict):
        self.macros = macros
        self.constants = set(_CL_CONSTANTS)
        for k, v in macros.items():
            if isinstance(v, (int, float)) or (isinstance(v, str) and re.fullmatch(r"[\s\d.eExXa-fA-FpP+\-*/()fFuU]+", v)):
                self.constants.add(k)
        self.types = set(re.findall(r"\}\s*(\w+)\s*;", text)) | set(re.findall(r"typedef\s+[^;{}]*?\b(\w+)\s*;", text))
        self.functions = {}
        depth, i = 0, 0
        head = re.compile(r"(?:__kernel\s+|kernel\s+)?(?:inline\s+)?(?:[\w]+\s+\**\s*)+?(\w+)\s*\(([^;{}]*?)\)\s*\{")
        while i < len(text):
            c = text[i]
            if depth == 0:
                m = head.match(text, i)
                if m and m.group(1) not in ("if", "for", "while", "switch"):
                    j, d = m.end(), 1
                    while d:
                        d += {"{": 1, "}": -1}.get(text[j], 0)
                        j += 1
                    self.functions[m.group(1)] = _tokens(text[m.end():j - 1])
                    i = j
                    continue
            depth += {"{": 1, "}": -1}.get(c, 0)
            i += 1
        self._memo = {}

    # ------------------------------------------------------------------ public
    def count(self, name: str) -> Counter:
        if name not in self.functions:
            raise KeyError(f"{name}: no such function in the kernel sources")
        if name not in self._memo:
            self._memo[name] = Counter()   # recursion guard
            self._memo[name] = _Body(self, self.functions[name]).statements(loop=False)
        return Counter(self._memo[name])

    def loop_body(self, name: str) -> Counter:
        toks = self.functions[name]
        i = toks.index("for")
        j = _match(toks, i + 1)          # the ')' closing the for header
        body = _Body(self, toks[j + 1:])
        return body.statement(loop=True)

    def is_type(self, tok: str) -> bool:
        return tok in self.types or bool(_BASE_TYPES.match(tok))


def _match(toks, i):
    """Index of the bracket closing the one at toks[i]."""
    pairs = {"(": ")", "[": "]", "{": "}"}
    o, c, d = toks[i], pairs[toks[i]], 0
    for j in range(i, len(toks)):
        d += (toks[j] == o) - (toks[j] == c)
        if d == 0:
            return j
    raise _Unsupported("unbalanced brackets")


_BIN = {"*": 13, "/": 13, "%": 13, "+": 12, "-": 12, "<<": 11, ">>": 11, "<": 10, ">": 10, "<=": 10, ">=": 10,
        "==": 9, "!=": 9, "&": 8, "^": 7, "|": 6, "&&": 5, "||": 4}
_ASSIGN = {"=", "+=", "-=", "*=", "/=", "%=", "&=", "|=", "^=", "<<=", ">>="}


class _Body:
    def __init__(self, counter: OpCounter, toks: list[str]):
        self.c, self.t, self.p = counter, toks, 0
        self.local_consts = set()

    def peek(self, k=0):
        return self.t[self.p + k] if self.p + k < len(self.t) else None

    def take(self, want=None):
        tok = self.peek()
        if want is not None and tok != want:
            raise _Unsupported(f"expected {want!r}, got {tok!r}")
        self.p += 1
        return tok

    # ------------------------------------------------------------------ statements
    def statements(self, loop):
        total = Counter()
        while self.peek() is not None and self.peek() != "}":
            total += self.statement(loop)
        return total

    def statement(self, loop):
        tok = self.peek()
        if tok == "{":
            self.take()
            n = self.statements(loop)
            self.take("}")
            return n
        if tok == ";":
            self.take()
            return Counter()
        if tok in ("for", "while", "do", "switch"):
            raise _Unsupported(f"'{tok}' inside a counted function: count its body with loop_body()")
        if tok in ("continue", "break"):
            self.take()
            self.take(";")
            return Counter()
        if tok == "if":   # branchless assumption: the condition and every branch are counted
            self.take()
            self.take("(")
            n, _ = self.expr()
            self.take(")")
            n += self.statement(loop)
            if self.peek() == "else":
                self.take()
                n += self.statement(loop)
            return n
        if tok == "return":
            self.take()
            n = Counter()
            if self.peek() != ";":
                n, _ = self.expr()
            self.take(";")
            return n
        if self._is_declaration():
            return self.declaration()
        n, _ = self.expr()
        self.take(";")
        return n

    def _is_declaration(self):
        k = 0
        is_const = False
        while self.peek(k) in _QUALIFIERS:
            is_const |= self.peek(k) == "const"
            k += 1
        tok, nxt = self.peek(k), self.peek(k + 1)
        return tok is not None and self.c.is_type(tok) and nxt is not None and (re.match(r"[A-Za-z_]", nxt) or nxt == "*")

    def declaration(self):
        is_const = False
        while self.peek() in _QUALIFIERS:
            is_const |= self.take() == "const"
        self.take()   # the type
        total = Counter()
        while True:
            while self.peek() == "*":
                self.take()
            name = self.take()
            if self.peek() == "[":
                self.p = _match(self.t, self.p) + 1
            if self.peek() == "=":
                self.take()
                n, const = self.expr(2)
                total += n
                if is_const and const:
                    self.local_consts.add(name)
            if self.peek() == ",":
                self.take()
                continue
            self.take(";")
            return total

    # ------------------------------------------------------------------ expressions
    def expr(self, min_prec=0):
        """Pratt parser: returns (Counter, is_constant)."""
        n, const = self.unary()
        while True:
            op = self.peek()
            if op in _ASSIGN and min_prec <= 2:
                self.take()
                rn, _ = self.expr(2)
                n += rn
                if op != "=":
                    n[op[:-1] if op[:-1] in ("+", "-", "*", "/") else "int"] += 1
                const = False
                continue
            if op == "?" and min_prec <= 3:
                self.take()
                bn, bc = self.expr(0)
                self.take(":")
                cn, cc = self.expr(3)
                n += bn + cn
                if not (const and bc and cc):
                    n["?:"] += 1
                const = const and bc and cc
                continue
            prec = _BIN.get(op)
            if prec is None or prec < min_prec or prec <= 3 and min_prec > prec:
                return n, const
            self.take()
            rn, rc = self.expr(prec + 1)
            n += rn
            if not (const and rc):
                if op in ("+", "-", "*", "/"):
                    n[op] += 1
                elif op in ("<", ">", "<=", ">=", "==", "!="):
                    n["cmp"] += 1
                elif op in ("&&", "||"):
                    n["logic"] += 1
                else:
                    n["int"] += 1
            const = const and rc

    def unary(self):
        tok = self.peek()
        if tok in ("-", "+", "!", "~", "*", "&", "++", "--"):
            self.take()
            n, const = self.unary()
            if tok == "-" and not const:
                n["neg"] += 1
            elif tok == "!" and not const:
                n["logic"] += 1
            return n, const and tok in ("-", "+", "!", "~")
        if tok == "(" and self.c.is_type(self.peek(1) or "") and self.peek(2) == ")":
            self.p += 3                                  # a cast, or a vector literal (type)(a, b, ...)
            if self.peek() == "(":
                self.take()
                n, const = self.args(")")
                return self.postfix(n, const)
            n, const = self.unary()
            return n, const
        return self.postfix(*self.primary())

    def args(self, close):
        n, const = Counter(), True
        while self.peek() != close:
            an, ac = self.expr(2)
            n += an
            const &= ac
            if self.peek() == ",":
                self.take()
        self.take(close)
        return n, const

    def primary(self):
        tok = self.take()
        if tok == "(":
            n, const = self.expr(0)
            self.take(")")
            return n, const
        if re.match(r"[\d.]", tok):
            return Counter(), True
        if not re.match(r"[A-Za-z_]", tok):
            raise _Unsupported(f"unexpected {tok!r}")
        if self.peek() == "(":
            self.take()
            n, const = self.args(")")
            if tok in self.c.functions:
                return n + self.c.count(tok), False
            if const:
                return n, True                           # e.g. sqrt(M_PI_F): folded
            n[tok] += 1
            return n, False
        return Counter(), tok in self.c.constants or tok in self.local_consts

    def postfix(self, n, const):
        while True:
            tok = self.peek()
            if tok in (".", "->"):
                self.take()
                self.take()
                const = False
            elif tok == "[":
                self.p = _match(self.t, self.p) + 1
                const = False
            elif tok in ("++", "--"):
                self.take()
            else:
                return n, const


def flops(count: Counter) -> int:
    """Flops of a count: arithmetic operators and built-in calls (not comparisons or logic)."""
    return int(sum(v for k, v in count.items() if k not in _NOT_FLOPS))


def kernel_sources(names=("common.h", "ggx.h", "sg.h", "sg_shading.cl")) -> list[str]:
    from .device import kernel_dir

    out = []
    for n in names:
        with open(os.path.join(kernel_dir(), n), encoding="utf-8") as fh:
            out.append(fh.read())
    return out


def shading_op_counts(defines: dict | None = None) -> dict:
    """Operation counts of cl_kernels/sg_shading.cl's light loop for a build configuration
    (default: the pipeline default, accurate diffuse + NDF-filtering glossy, every path on).
    Returns {"per_pair": Counter (both lobes of one VSGL), "per_lobe": Counter (shade_lobe),
    "functions": {name: Counter} for the functions the loop calls}."""
    d = {"VW": 16, "DIFFUSE_METHOD": 0, "GLOSSY_METHOD": 0, "HAVE_GLOSSY_RECEIVERS": 1,
         "HAVE_DIFFUSE_LOBES": 1, "HAVE_SPECULAR_LOBES": 1, **(defines or {})}
    text, macros = preprocess(kernel_sources(), d)
    oc = OpCounter(text, macros)
    fns = ["r3_dot", "r3_cross", "r3_normalize_or", "sg_expm1_over_x", "sg_integral", "sg_product", "sg_incoming",
           "sg_hemi_factor", "vmf_hemisphere_fraction", "sg_cosine_upper", "sg_cosine_lower",
           "sg_clamped_cosine_accurate" if d["DIFFUSE_METHOD"] == 0 else "sg_clamped_cosine_cheap"]
    if d["HAVE_GLOSSY_RECEIVERS"]:
        fns.append("sg_glossy_ndf" if d["GLOSSY_METHOD"] == 0 else "sg_glossy_asg")
    fns.append("shade_lobe")
    return {"per_pair": oc.loop_body("sg_shade"), "per_lobe": oc.count("shade_lobe"),
            "functions": {f: oc.count(f) for f in fns}, "defines": d}
