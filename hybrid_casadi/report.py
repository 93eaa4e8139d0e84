"""Human-readable one-screen summaries of result objects (the JSON is the contract)."""

from __future__ import annotations


def _mm(v) -> str:
    return "[" + ", ".join(f"{1e3 * x:8.3f}" for x in v) + "] mm"


def summarize_forward(r: dict) -> str:
    lines = [f"model {r['model']}: {r['status']}", f"  tube tip   {_mm(r['tube_tip'])}",
             f"  tip        {_mm(r['tip'])}",
             "  tip dir    [" + ", ".join(f"{x:+.4f}" for x in r["tip_direction"]) + "]"]
    if r.get("solver"):
        s = r["solver"]
        lines.append(f"  solver     {s.get('status')} in {s.get('iterations')} it, "
                     f"{1e3 * s.get('seconds', 0.0):.1f} ms, max violation {s.get('max_violation', 0.0):.2e}")
    if r.get("stable") is not None:
        lines.append(f"  stable     {r['stable']}")
    return "\n".join(lines)


def summarize_ik(r: dict) -> str:
    lines = [f"ik: {r['status']}" + (f" ({r['reason']})" if r.get("reason") else "")]
    if r.get("tendon_tensions") is not None:
        lines.append("  tensions   " + ", ".join(f"{t:.4f} N" for t in r["tendon_tensions"]))
    if r.get("base_rotation") is not None:
        lines.append(f"  phi        {r['base_rotation']:+.5f} rad")
    if r.get("field_direction") is not None:
        lines.append("  field dir  [" + ", ".join(f"{x:+.4f}" for x in r["field_direction"]) + "]")
    if r.get("tip") is not None:
        lines.append(f"  tip        {_mm(r['tip'])}")
    if r.get("position_error") is not None:
        lines.append(f"  errors     {1e3 * r['position_error']:.4f} mm, "
                     f"{r['direction_error'] * 57.29578:.4f} deg")
    return "\n".join(lines)


def summarize_workspace(r: dict) -> str:
    lines = [f"workspace: r_d = {1e3 * r['r_d']:.3f} mm, chain length n d = {1e3 * r['chain_length']:.3f} mm",
             f"  dexterous band {1e3 * r['dexterous_band'][0]:.3f} .. {1e3 * r['dexterous_band'][1]:.3f} mm"]
    return "\n".join(lines)
