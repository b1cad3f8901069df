"""Calibrate a virtual ARIA from the ten poses of the paper's calibration tool (Table 2).

A virtual ARIA with manufacturing errors of up to 5 mm / 5 deg (paper sec. 2.4) is driven into
the fixture slots by inverse kinematics; its measured poses carry 0.05 mm / 0.01 deg of noise.
The three identification algorithms of sec. 4.1.3 recover the 24 parameters; the script prints
the errors before and after on poses the calibration never saw.

Run: python examples/calibrate_virtual_aria.py
"""

from __future__ import annotations

import numpy as np

from kincal.dataset import Dataset
from kincal.fixture import aria_table2, reach
from kincal.identification import identify
from kincal.kinematics import forward_kinematics
from kincal.robots import aria
from kincal.simulation import perturb_parameters, perturb_poses
from kincal.spatial import pose_error


def main(seed: int = 7) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    nominal = aria()
    true = perturb_parameters(nominal, rng=rng)
    slots = reach(true, aria_table2())
    assert slots.all_success, "a fixture slot is out of reach"
    T = perturb_poses(forward_kinematics(true, slots.q), 5e-5, np.deg2rad(0.01), rng)
    data = Dataset(q=slots.q, T=T)
    # held-out validation: configurations near the slots
    q_val = slots.q[rng.integers(0, 10, 200)] + rng.normal(0.0, 0.05, (200, 6))
    T_val = forward_kinematics(true, q_val)

    def worst_mm(robot):  # type: ignore[no-untyped-def]
        e = pose_error(T_val, forward_kinematics(robot, q_val))
        return float(np.max(np.linalg.norm(e[:, :3], axis=1)) * 1e3)

    results = {"NOM": worst_mm(nominal)}
    for method in ("ols", "opt1", "opt2"):
        r = identify(nominal, data, method, sigma_pos=5e-5, sigma_rot=np.deg2rad(0.01))
        assert r.success, r.message
        results[method.upper()] = worst_mm(r.robot)
    for name, v in results.items():
        print(f"{name:>4}: worst position error near the fixture {v:8.3f} mm")
    return results


if __name__ == "__main__":
    main()
