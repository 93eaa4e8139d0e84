"""A new user's first script: forward solve, inverse kinematics and a 5-case tension sweep,
with nothing but ``import hybrid_casadi as hc``.

Run from the repository root: ``python scripts/example_api.py`` (about 10 s).
"""

import numpy as np

import hybrid_casadi as hc

# 1. forward statics of the paper's robot: 1.4 kg on the tendon, 8 balls out, magnet along +y
problem = hc.load_problem("problems/paper.toml",
                          {"tube.tendons.0.tension": 13.734, "chain.extended_balls": 8})
fwd = hc.forward(problem, model="coupled")
print(f"forward ({fwd.model}): {fwd.status}, stable {fwd.stable}")
print("  distal ball  [" + ", ".join(f"{1e3 * c:7.2f}" for c in fwd.tip) + "] mm")
print("  tube tip     [" + ", ".join(f"{1e3 * c:7.2f}" for c in fwd.tube_tip) + "] mm")

# 2. inverse kinematics on the sequential (paper's) model: a goal it reaches by construction
#    (the forward solution at another tension) is met again from the problem's own inputs
target = hc.forward(hc.with_values(problem, {"tube.tendons.0.tension": 6.0}))
ik = hc.inverse(problem, target.tip, target.tip_direction, model="sequential")
print(f"ik: {ik.status}, tension {ik.tendon_tensions[0]:.4f} N (6 N built in), "
      f"error {1e3 * ik.position_error:.2e} mm, {np.degrees(ik.direction_error):.2e} deg")

# 3. a 5-case tension sweep (continuation: each case starts from the previous one)
for r in hc.sweep(problem, {"tube.tendons.0.tension": np.linspace(0.0, 13.734, 5)}):
    tension = r["case"]["inputs"]["tube.tendons.0.tension"]
    print(f"  {tension:6.3f} N: tip x = {1e3 * r.tip[0]:7.2f} mm, {r.status}, stable {r.stable}")

# every result is the CLI's JSON too
assert fwd.to_json().startswith("{")
