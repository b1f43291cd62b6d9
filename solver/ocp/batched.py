# SPDX-License-Identifier: GPL-3.0-or-later
"""A per-sample kernel's C evaluated for LANES samples at once: the C source of a compiled kernel (compiled.py).

CasADi writes a kernel as straight-line C over one sample's scalars (about 200 000 operations for the Hessian).
This module takes that C and writes, beside it, the same statements over vectors of LANES doubles (GCC's and
clang's vector extensions), one lane per sample, compiled for AVX2 (`target("avx2")`) and chosen at run time where
the CPU has it; elsewhere, and on compilers or CPUs without it, the library runs the scalar C sample by sample.
The lanes know CasADi's arithmetic, its math calls (sin, cos, sqrt...), comparisons and selections (if_else, lane
by lane); a kernel with any other statement gets the scalar C alone.
Either way each lane performs the scalar code's operations in the same order with the same rounding (no fused
multiply-adds: FLAGS -ffp-contract=off; the same libm calls for sin and cos), so the numbers are the scalar
kernel's bit for bit (tests/test_compiled.py checks both paths against the VM). The Hessian kernel runs 2.5x
faster on this machine's AVX2 (docs/performance.md).

The library exports `name`, taking LANES samples: inputs marked per-sample hold LANES columns (sample k's values
after sample k-1's), the others (the loads, the body) one column shared by all; every output holds LANES copies
of the per-sample pattern side by side. ocp/kernels.py maps it over the grid (padding the last group of LANES).
"""
from __future__ import annotations

import re
from collections.abc import Callable

import casadi as ca

__all__ = ["LANES", "source"]

LANES = 4
_MATH = ("sin", "cos", "tan", "sqrt", "fabs", "exp", "log")
_COMPARE = {"<=": "le", "<": "lt", ">=": "ge", ">": "gt", "==": "eq", "!=": "ne"}
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?"
_OPERAND = rf"a\d+|{_NUMBER}"


def _batched_shape(sp: ca.Sparsity, per_sample: bool) -> ca.Sparsity:
    """The batched function's sparsity for a per-sample pattern `sp`: LANES copies side by side, or `sp` itself
    for an input shared by all samples."""
    return ca.horzcat(*[sp] * LANES) if per_sample else sp


def _sparsity_array(sp: ca.Sparsity) -> list[int]:
    """CasADi's compressed column form of `sp`: nrow, ncol, colind (ncol + 1), row (nnz)."""
    return [sp.size1(), sp.size2(), *sp.colind(), *sp.row()]


def _vector_body(code: str, n_in: int, strides_in: list[int], strides_out: list[int]) -> str:
    """The statements of CasADi's casadi_f0 (the one SX function of `code`) over vectors of LANES lanes: lane k
    reads input i at offset k * strides_in[i] (0: shared) and writes output o at k * strides_out[o]. Raises
    ValueError on a statement this rewriting does not know (the library then keeps the scalar C alone)."""
    def load(m: re.Match) -> str:
        i, j = int(m.group(2)), int(m.group(3))
        if i >= n_in:
            raise ValueError(f"input {i} of {n_in}")
        return f"{m.group(1)}=(santos_v){{{', '.join(f'arg[{i}][{j + k * strides_in[i]}]' for k in range(LANES))}}};"

    def store(m: re.Match) -> str:
        o, j, a = int(m.group(1)), int(m.group(2)), m.group(3)
        return f"if (res[{o}]!=0) {{ {' '.join(f'res[{o}][{j + k * strides_out[o]}]={a}[{k}];' for k in range(LANES))} }}"

    def lane(x: str) -> str:                     # an operand as a vector: a variable, or a constant broadcast
        return x if x.startswith("a") else f"santos_zero+({x})"

    # (statement, its lanes' version), in CasADi's code generator's forms
    rules: list[tuple[str, Callable[[re.Match], str]]] = [
        (r"casadi_real (a.*)", lambda m: f"santos_v {m.group(1)}"),
        (r"(a\d+)=arg\[(\d+)\]\? arg\[\d+\]\[(\d+)\] : 0;", load),
        (r"if \(res\[(\d+)\]!=0\) res\[\d+\]\[(\d+)\]=(a\d+);", store),
        (rf"(a\d+)=({_NUMBER});", lambda m: f"{m.group(1)}={lane(m.group(2))};"),
        (r"(a\d+)=(" + "|".join(_MATH) + r")\((a\d+)\);", lambda m: f"{m.group(1)}=santos_{m.group(2)}({m.group(3)});"),
        (r"(a\d+)=\((a\d+)(<=|<|>=|>|==|!=)(a\d+)\);",                 # 1 or 0, as in C
         lambda m: f"{m.group(1)}=santos_{_COMPARE[m.group(3)]}({m.group(2)}, {m.group(4)});"),
        (r"(a\d+)=\(!(a\d+)\);", lambda m: f"{m.group(1)}=santos_not({m.group(2)});"),
        (rf"(a\d+)=\((a\d+)\?({_OPERAND}):({_OPERAND})\);",               # if_else, lane by lane
         lambda m: f"{m.group(1)}=santos_select({m.group(2)}, {lane(m.group(3))}, {lane(m.group(4))});"),
        (r"(a\d+)=casadi_sq\((a\d+)\);", lambda m: f"{m.group(1)}=({m.group(2)}*{m.group(2)});"),   # x*x
        # arithmetic: a=(a op a), a=(-a), a=(c op a), a=(a op c): vector-vector or vector-scalar, as it stands
        (rf"a\d+=\((?:-?a\d+|{_NUMBER})(?:[-+*/](?:a\d+|{_NUMBER}))?\);", lambda m: m.group(0)),
        # the upper halves of the AVX registers cleared before the SSE code that follows (IPOPT, the VM, the
        # linear solver): left dirty, every later SSE instruction waits on them (whole solves took 1.1-1.4x as
        # long with kernels twice as fast; GCC emits no vzeroupper for a target("avx2") function at -O1)
        (r"return 0;", lambda m: "__builtin_ia32_vzeroupper();\n  return 0;"),
    ]
    compiled_rules = [(re.compile(pattern), rewrite) for pattern, rewrite in rules]
    start = code.index("static int casadi_f0(")
    body = code[code.index("{", start) + 1:code.index("\n}\n", start)]
    out = []
    for line in body.splitlines():
        s = line.strip()
        if not s:
            continue
        for pattern, rewrite in compiled_rules:
            if (m := pattern.fullmatch(s)) is not None:
                out.append("  " + rewrite(m))
                break
        else:
            raise ValueError(f"a statement the lanes do not handle: {s[:80]}")
    return "\n".join(out)


def source(fn: ca.Function, per_sample: tuple[bool, ...]) -> str:
    """The C source of the library exporting fn.name() over LANES samples (see the module docstring): CasADi's
    scalar C of fn, renamed, the lanes' version of it where it can be written, and the batched entry points."""
    name = fn.name()
    one = ca.Function(f"{name}_one", fn.sx_in(), fn.call(fn.sx_in()), fn.name_in(), fn.name_out())
    gen = ca.CodeGenerator(f"{name}_one.c", {"with_header": False})
    gen.add(one)
    code = gen.dump()
    n_in, n_out = fn.n_in(), fn.n_out()
    strides_in = [fn.nnz_in(i) if per_sample[i] else 0 for i in range(n_in)]
    strides_out = [fn.nnz_out(o) for o in range(n_out)]
    try:
        vector = _vector_body(code, n_in, strides_in, strides_out)
    except ValueError:
        vector = None
    sp_in = [_sparsity_array(_batched_shape(fn.sparsity_in(i), per_sample[i])) for i in range(n_in)]
    sp_out = [_sparsity_array(_batched_shape(fn.sparsity_out(o), True)) for o in range(n_out)]

    def table(label: str, arrays: list[list[int]]) -> str:
        rows = [f"static const casadi_int {label}{k}[{len(a)}] = {{{', '.join(map(str, a))}}};"
                for k, a in enumerate(arrays)]
        return "\n".join(rows)

    parts = [code, "\n/* ---- the batched library: LANES samples per call (solver/ocp/batched.py) ---- */\n",
             f"#define SANTOS_LANES {LANES}\n",
             table("santos_sp_in", sp_in), table("santos_sp_out", sp_out),
             f"static const casadi_int santos_stride_in[{n_in}] = {{{', '.join(map(str, strides_in))}}};",
             f"static const casadi_int santos_stride_out[{n_out}] = {{{', '.join(map(str, strides_out))}}};"]
    if vector is not None:
        parts.append(_VECTOR_HEAD + "SANTOS_VECTOR static int santos_lanes(const casadi_real** arg, casadi_real** res) {\n"
                     + vector + "\n}\n#endif\n")
    entry = _ENTRY.replace("SP_IN", ", ".join(f"santos_sp_in{i}" for i in range(n_in)))
    entry = entry.replace("SP_OUT", ", ".join(f"santos_sp_out{o}" for o in range(n_out)))
    parts.append(entry.replace("NAME", name).replace("N_IN", str(n_in)).replace("N_OUT", str(n_out)))
    return "\n".join(parts)


_VECTOR_HEAD = """#if (defined(__GNUC__) || defined(__clang__)) && (defined(__x86_64__) || defined(__i386__))
#define SANTOS_HAVE_LANES 1
#define SANTOS_VECTOR __attribute__((target("avx2")))
typedef double santos_v __attribute__((vector_size(8 * SANTOS_LANES)));
static const santos_v santos_zero = {0};
""" + "".join(f"""SANTOS_VECTOR static inline santos_v santos_{f}(santos_v x) {{
  santos_v r; for (int k = 0; k < SANTOS_LANES; ++k) r[k] = {f}(x[k]); return r; }}
""" for f in _MATH) + "".join(f"""SANTOS_VECTOR static inline santos_v santos_{name}(santos_v x, santos_v y) {{
  santos_v r; for (int k = 0; k < SANTOS_LANES; ++k) r[k] = x[k] {op} y[k]; return r; }}
""" for op, name in _COMPARE.items()) + """SANTOS_VECTOR static inline santos_v santos_not(santos_v x) {
  santos_v r; for (int k = 0; k < SANTOS_LANES; ++k) r[k] = !x[k]; return r; }
SANTOS_VECTOR static inline santos_v santos_select(santos_v c, santos_v x, santos_v y) {
  santos_v r; for (int k = 0; k < SANTOS_LANES; ++k) r[k] = c[k] ? x[k] : y[k]; return r; }
"""

_ENTRY = """
static int santos_use_lanes = 1;      /* 0: the scalar C sample by sample (tests check both) */
CASADI_SYMBOL_EXPORT void NAME_use_lanes(int on) { santos_use_lanes = on; }
CASADI_SYMBOL_EXPORT int NAME_lanes_available(void) {
#if defined(SANTOS_HAVE_LANES)
  return __builtin_cpu_supports("avx2") ? 1 : 0;
#else
  return 0;
#endif
}
CASADI_SYMBOL_EXPORT int NAME(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  const casadi_real* arg1[N_IN];
  casadi_real* res1[N_OUT];
  int i, k;
#if defined(SANTOS_HAVE_LANES)
  if (santos_use_lanes && __builtin_cpu_supports("avx2")) {
    int all = 1;
    for (i = 0; i < N_IN; ++i) all = all && arg[i] != 0;
    if (all) return santos_lanes(arg, res);
  }
#endif
  for (k = 0; k < SANTOS_LANES; ++k) {
    for (i = 0; i < N_IN; ++i) arg1[i] = arg[i] ? arg[i] + k * santos_stride_in[i] : 0;
    for (i = 0; i < N_OUT; ++i) res1[i] = res[i] ? res[i] + k * santos_stride_out[i] : 0;
    if (NAME_one(arg1, res1, iw, w, mem)) return 1;
  }
  return 0;
}
CASADI_SYMBOL_EXPORT int NAME_checkout(void) { return 0; }
CASADI_SYMBOL_EXPORT void NAME_release(int mem) { (void)mem; }
CASADI_SYMBOL_EXPORT void NAME_incref(void) {}
CASADI_SYMBOL_EXPORT void NAME_decref(void) {}
CASADI_SYMBOL_EXPORT casadi_int NAME_n_in(void) { return N_IN; }
CASADI_SYMBOL_EXPORT casadi_int NAME_n_out(void) { return N_OUT; }
CASADI_SYMBOL_EXPORT const casadi_int* NAME_sparsity_in(casadi_int i) {
  static const casadi_int* sp[N_IN] = {SP_IN};
  return i >= 0 && i < N_IN ? sp[i] : 0;
}
CASADI_SYMBOL_EXPORT const casadi_int* NAME_sparsity_out(casadi_int i) {
  static const casadi_int* sp[N_OUT] = {SP_OUT};
  return i >= 0 && i < N_OUT ? sp[i] : 0;
}
CASADI_SYMBOL_EXPORT int NAME_work(casadi_int *sz_arg, casadi_int* sz_res, casadi_int *sz_iw, casadi_int *sz_w) {
  return NAME_one_work(sz_arg, sz_res, sz_iw, sz_w);
}
"""
