"""Human-readable one-screen summaries of result objects (the JSON is the contract)."""

from __future__ import annotations


def _mm(v) -> str:
    return "[" + ", ".join(f"{1e3 * x:8.3f}" for x in v) + "] mm"


def _unit(v) -> str:
    return "[" + ", ".join(f"{x:+.4f}" for x in v) + "]"


def _ms(x) -> str:
    return "-" if x is None else f"{1e3 * x:.1f} ms"


def timing_line(s: dict) -> str:
    """``time  build 812.3 ms (NLP, once per structure), solve 41.0 ms (IPOPT 12.5 ms), total ...``."""
    parts = []
    if s.get("build_seconds") is not None:
        parts.append(f"build {_ms(s['build_seconds'])} (NLP, once per structure)")
    if s.get("solve_seconds") is not None:
        ipopt = f" (IPOPT {_ms(s['ipopt_seconds'])})" if s.get("ipopt_seconds") is not None else ""
        parts.append(f"solve {_ms(s['solve_seconds'])}{ipopt}")
    parts.append(f"total {_ms(s.get('seconds'))}")
    return "  time       " + ", ".join(parts)


def summarize_forward(r: dict) -> str:
    lines = [f"model {r['model']}: {r['status']}" + (f" ({r['reason']})" if r.get("reason") else ""),
             f"  tube tip   {_mm(r['tube_tip'])}",
             f"  tip        {_mm(r['tip'])}",
             "  tip dir    " + _unit(r["tip_direction"])]
    if r.get("stable") is not None:
        lines.append(f"  stable     {r['stable']}")
    if r.get("solver"):
        s = r["solver"]
        if s.get("iterations"):
            lines.append(f"  solver     {s.get('status')} in {s.get('iterations')} it, "
                         f"max violation {s.get('max_violation') or 0.0:.2e}")
        lines.append(timing_line(s))
    return "\n".join(lines)


def summarize_ik(r: dict, placed: bool = False) -> str:
    """The ik summary; ``placed``: the magnet pose was chosen by the solve (--place-magnet)."""
    lines = [f"ik: {r['status']}" + (f" ({r['reason']})" if r.get("reason") else "")]
    if r.get("tendon_tensions") is not None:
        lines.append("  tensions   " + ", ".join(f"{t:.4f} N" for t in r["tendon_tensions"]))
    if r.get("base_rotation") is not None:
        lines.append(f"  phi        {r['base_rotation']:+.5f} rad")
    if r.get("field_direction") is not None:
        lines.append("  field dir  " + _unit(r["field_direction"]))
    magnet = r.get("magnet") or {}
    if magnet.get("position") is not None:
        label = "magnet (chosen)" if placed else "magnet"
        lines.append(f"  {label:<10} position {_mm(magnet['position'])}, "
                     f"dipole {_unit(magnet['direction'])}")
    if r.get("tip") is not None:
        lines.append(f"  tip        {_mm(r['tip'])}")
    if r.get("position_error") is not None:
        lines.append(f"  errors     {1e3 * r['position_error']:.4f} mm, "
                     f"{r['direction_error'] * 57.29578:.4f} deg")
    for w in r.get("warnings") or []:
        if w.startswith("hint:"):
            lines.append(f"  {w}")
    if r.get("solver"):
        lines.append(timing_line(r["solver"]))
    return "\n".join(lines)


def summarize_workspace(r: dict) -> str:
    lines = [f"workspace: r_d = {1e3 * r['r_d']:.3f} mm, chain length n d = {1e3 * r['chain_length']:.3f} mm",
             f"  dexterous band {1e3 * r['dexterous_band'][0]:.3f} .. {1e3 * r['dexterous_band'][1]:.3f} mm"]
    return "\n".join(lines)
