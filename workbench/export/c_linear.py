"""C99 source of a linear controller in its deployment form (:mod:`workbench.export.realization`).

One ``.c`` and one ``.h`` file, no allocation, no dependency beyond ``<math.h>``; a double and
a float variant of the same realization (each with its own static state):

    void P_init(void);                                   zero state
    void P_reset(const double u0[P_N_OUT]);              bumpless: first output u0 at zero error
    int  P_step(const double y[P_N_IN], double u[P_N_OUT]);   1 when an input saturated
    void P_init_f(void); void P_reset_f(const float u0[]); int P_step_f(const float y[], float u[]);
    void P_state(double x[P_N_STATES]); void P_state_f(float x[P_N_STATES]);   the state [xi, s]

``y`` is the servo error ``y - r`` of the measured outputs (the controller convention of
``docs/controller.md``); ``u`` is applied from the next sample.
"""

from __future__ import annotations

import json
import re

import numpy as np

from ..errors import ConfigError
from .realization import Realization

__all__ = ["c_identifier", "c_array", "c_header_comment", "linear_c_sources"]


def c_identifier(text: str, what: str = "prefix") -> str:
    """``text`` checked as a C identifier prefix (letters, digits, ``_``; not starting with a digit)."""
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]{0,40}", str(text)):
        raise ConfigError(f"{what}: expected a C identifier (letters, digits, '_', not starting with a digit, "
                          f"at most 41 characters), got {text!r}")
    return str(text)


def _num(v: float, ctype: str) -> str:
    if np.isinf(v):
        return ("-" if v < 0 else "") + ("HUGE_VALF" if ctype == "float" else "HUGE_VAL")
    if ctype == "float":
        f = float(np.float32(v))
        if f == 0.0:
            return "0.0f"
        return f"{f:.9e}f"
    return "0.0" if v == 0.0 else f"{float(v):.17e}"


def c_array(name: str, values, ctype: str = "double", *, static: bool = True, const: bool = True) -> str:
    """A C array definition of ``values`` (flattened row-major); empty arrays get one zero."""
    a = np.asarray(values, float).ravel()
    body = ", ".join(_num(v, ctype) for v in a) if a.size else _num(0.0, ctype)
    words = ("static " if static else "") + ("const " if const else "") + ctype
    lines, line = [], ""
    for item in body.split(", "):
        if len(line) + len(item) > 110:
            lines.append(line.rstrip())
            line = ""
        line += item + ", "
    lines.append(line.rstrip(", "))
    return f"{words} {name}[{max(a.size, 1)}] = {{\n    " + "\n    ".join(lines) + "\n};\n"


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


def c_header_comment(title: str, info: dict) -> str:
    """A block comment with the controller's name, rate, channels and specification."""
    lines = [f"/* {title}", " *"]
    for k, v in info.items():
        text = v if isinstance(v, str) else json.dumps(v, default=str)
        lines.append(f" * {k}: {text}".replace("*/", "* /"))
    lines.append(" */")
    return "\n".join(lines) + "\n"


def _names_block(prefix: str, inputs, outputs, spec: str) -> tuple[str, str]:
    decl = (f"extern const char *const {prefix}_input_names[{prefix.upper()}_N_IN];\n"
            f"extern const char *const {prefix}_output_names[{prefix.upper()}_N_OUT];\n"
            f"extern const char {prefix}_specification[];\n")
    P = prefix.upper()
    defs = (f"const char *const {prefix}_input_names[{P}_N_IN] = {{{', '.join(_c_string(s) for s in inputs)}}};\n"
            f"const char *const {prefix}_output_names[{P}_N_OUT] = {{{', '.join(_c_string(s) for s in outputs)}}};\n"
            f"const char {prefix}_specification[] = {_c_string(spec)};\n")
    return decl, defs


_LINEAR_BODY = r"""
/* ---- {ctype} variant ---------------------------------------------------------------- */
static {ctype} x{sfx}[NX_ALLOC], s{sfx}[NS_ALLOC];

static void mv{sfx}(int r, int c, const {ctype} *M, const {ctype} *v, {ctype} *out, int add)
{{
    int i, j;
    for (i = 0; i < r; ++i) {{
        {ctype} acc = add ? out[i] : ({ctype})0;
        for (j = 0; j < c; ++j) acc += M[i * c + j] * v[j];
        out[i] = acc;
    }}
}}

void {p}_init{sfx}(void)
{{
    int i;
    for (i = 0; i < NX_ALLOC; ++i) x{sfx}[i] = ({ctype})0;
    for (i = 0; i < NS_ALLOC; ++i) s{sfx}[i] = ({ctype})0;
}}

void {p}_reset{sfx}(const {ctype} u0[{P}_N_OUT])
{{
    int i, j;
    for (i = 0; i < NX + NS; ++i) {{
        {ctype} acc = ({ctype})0;
        for (j = 0; j < {P}_N_OUT; ++j) acc += R{sfx}[i * {P}_N_OUT + j] * u0[j];
        if (i < NX) x{sfx}[i] = acc; else s{sfx}[i - NX] = acc;
    }}
}}

void {p}_state{sfx}({ctype} out[{P}_N_STATES])
{{
    int i;
    for (i = 0; i < NX; ++i) out[i] = x{sfx}[i];
    for (i = 0; i < NS; ++i) out[NX + i] = s{sfx}[i];
}}

int {p}_step{sfx}(const {ctype} y[{P}_N_IN], {ctype} u[{P}_N_OUT])
{{
    {ctype} e[{P}_N_IN], w[{P}_N_OUT], ur[{P}_N_OUT], du[{P}_N_OUT], xn[NX_ALLOC], sn[NS_ALLOC];
    int i, j, b, sat = 0;
    /* 1. output (sensor) transformation */
    mv{sfx}({P}_N_IN, {P}_N_IN, Ty{sfx}, y, e, 0);
    /* 2. core output in decoupled units */
    mv{sfx}({P}_N_OUT, {P}_N_IN, De{sfx}, e, w, 0);
    if (NX) mv{sfx}({P}_N_OUT, NX, Cx{sfx}, x{sfx}, w, 1);
    if (NS) mv{sfx}({P}_N_OUT, NS, Ds{sfx}, s{sfx}, w, 1);
    /* 3. input transformation (decoupling) */
    mv{sfx}({P}_N_OUT, {P}_N_OUT, Tu{sfx}, w, ur, 0);
    /* 4. saturation */
    for (j = 0; j < {P}_N_OUT; ++j) {{
        {ctype} v = ur[j];
        if (v > umax{sfx}[j]) {{ v = umax{sfx}[j]; sat = 1; }}
        if (v < -umax{sfx}[j]) {{ v = -umax{sfx}[j]; sat = 1; }}
        u[j] = v;
        du[j] = v - ur[j];
    }}
    /* 5. core update: block-diagonal dynamics, inputs, anti-windup */
    for (b = 0; b < NB; ++b) {{
        int s0 = blk_start[b], k = blk_size[b], o = blk_offset[b];
        for (i = 0; i < k; ++i) {{
            {ctype} acc = ({ctype})0;
            for (j = 0; j < k; ++j) acc += Lam{sfx}[o + i * k + j] * x{sfx}[s0 + j];
            xn[s0 + i] = acc;
        }}
    }}
    if (NX) {{
        mv{sfx}(NX, {P}_N_IN, Be{sfx}, e, xn, 1);
        if (NS) mv{sfx}(NX, NS, Bs{sfx}, s{sfx}, xn, 1);
        if (sat) mv{sfx}(NX, {P}_N_OUT, Law{sfx}, du, xn, 1);
    }}
    /* 6. shift register of the delay states: the applied (saturated) inputs */
    for (i = 0; i < NS; ++i) sn[i] = shift_kind[i] ? s{sfx}[shift_from[i]] : u[shift_from[i]];
    for (i = 0; i < NX; ++i) x{sfx}[i] = xn[i];
    for (i = 0; i < NS; ++i) s{sfx}[i] = sn[i];
    return sat;
}}
"""


def linear_c_sources(r: Realization, prefix: str, info: dict) -> tuple[str, str]:
    """``(header, source)`` of the realization ``r`` with function prefix ``prefix``."""
    p = c_identifier(prefix)
    P = p.upper()
    nx, ns, l, m = r.n_x, r.n_s, r.n_in, r.n_out
    spec = json.dumps(info.get("specification", {}), default=str)
    decl, defs = _names_block(p, r.input_names, r.output_names, spec)
    head = c_header_comment(f"{r.name}: linear controller exported by workbench (C99, no allocation, libm only)",
                            info)
    header = (head + f"#ifndef {P}_H\n#define {P}_H\n\n"
              f"#define {P}_N_IN {l}\n#define {P}_N_OUT {m}\n#define {P}_N_STATES {nx + ns}\n"
              f"#define {P}_SAMPLE_RATE_HZ {1.0 / r.dt!r}\n#define {P}_SAMPLE_TIME_S {r.dt!r}\n\n" + decl +
              f"\nvoid {p}_init(void);\nvoid {p}_reset(const double u0[{P}_N_OUT]);\n"
              f"int {p}_step(const double y[{P}_N_IN], double u[{P}_N_OUT]);\n"
              f"void {p}_init_f(void);\nvoid {p}_reset_f(const float u0[{P}_N_OUT]);\n"
              f"int {p}_step_f(const float y[{P}_N_IN], float u[{P}_N_OUT]);\n"
              f"void {p}_state(double x[{P}_N_STATES]);\nvoid {p}_state_f(float x[{P}_N_STATES]);\n\n#endif\n")
    offs, o = [], 0
    for _, k in r.blocks:
        offs.append(o)
        o += k * k
    lam_packed = np.concatenate([r.Lam[s0:s0 + k, s0:s0 + k].ravel() for s0, k in r.blocks]) if r.blocks else []
    kinds = [0 if kind == "u" else 1 for kind, _ in r.shift_source]
    froms = [j for _, j in r.shift_source]
    nb = max(len(r.blocks), 1)

    def ints_(name, values, size):
        return f"static const int {name}[{size}] = {{{', '.join(str(int(v)) for v in values) or 0}}};\n"

    ints = (f"#define NX {nx}\n#define NS {ns}\n#define NB {len(r.blocks)}\n"
            f"#define NX_ALLOC {max(nx, 1)}\n#define NS_ALLOC {max(ns, 1)}\n"
            + ints_("blk_start", [s for s, _ in r.blocks], nb) + ints_("blk_size", [k for _, k in r.blocks], nb)
            + ints_("blk_offset", offs, nb) + ints_("shift_kind", kinds, max(ns, 1))
            + ints_("shift_from", froms, max(ns, 1)))
    src = [head, f'#include <math.h>\n#include "{p}.h"\n\n', defs, "\n", ints]
    for ctype, sfx in (("double", ""), ("float", "_f")):
        src.append(f"\n/* coefficients ({ctype}) */\n")
        for name, val in (("Ty", r.Ty), ("Tu", r.Tu), ("De", r.De), ("Cx", r.Cx), ("Ds", r.Ds), ("Be", r.Be),
                          ("Bs", r.Bs), ("Law", r.Law), ("Lam", lam_packed), ("umax", r.u_max), ("R", r.R)):
            src.append(c_array(name + sfx, val, ctype))
        src.append(_LINEAR_BODY.format(ctype=ctype, sfx=sfx, p=p, P=P))
    return header, "".join(src)
