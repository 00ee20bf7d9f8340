"""System description of adaptive cruise control (plant: :mod:`rise_cbf.plants.models.acc`).

Known part (what the controller knows)
--------------------------------------
x = (v, z): follower speed (m/s) and gap to the lead car (m); u = F_w / m (m/s^2)::

    xdot = f(x) + g u + d(x),   f(x) = (0, v_lead - v),   g = (1, 0)^T

The unknown part is the rolling resistance, d(x) = (-F_r(v) / m, 0) with
F_r = f0 + f1 v + f2 v^2 (Ames et al. 2014: 0.1 N, 5 N s/m, 0.25 N s^2/m^2, m = 1650 kg);
the RISE observer identifies it.

Barrier and relative degree
---------------------------
B(x) = T_h v - z <= 0 (keep at least the headway T_h = 1.8 s). grad B = (T_h, -1), so
grad B^T g = T_h != 0 everywhere: relative degree one in u. gamma = k_b B.

Input bounds: |u| <= 0.3 g0 = 2.943 m/s^2 (|F_w| <= 0.3 m g0).

Disturbance bound d_bar
-----------------------
||d|| = F_r(v) / m is increasing in v >= 0; on the operating region 0 <= v <= 30 m/s
(beyond any speed the nominal law reaches, v_des = 24 m/s),
||d|| <= F_r(30) / m = 375.1 / 1650 = 0.227 m/s^2. d_bar = 0.25 (10 % margin, e.g. for
f2 up to 0.28).

Remark 7 and the sample box
---------------------------
On the boundary B = 0 the best the bounded input can do is u = -u_max, and
K_UB(x) is nonempty iff -T_h u_max - (v_lead - v) + d_bar ||grad B|| <= k_b (z - T_h v),
i.e. at B = 0 iff v <= v_lead + T_h u_max - d_bar sqrt(1 + T_h^2) = 18.78 m/s. No choice
of k_b or d_bar helps: a headway constraint cannot be held at a closing speed above
T_h u_max = 5.3 m/s with 0.3 g of braking (Ames et al. use a braking-distance barrier for
that reason). Inside S the term k_b |B| adds margin: K_UB is nonempty wherever
z - T_h v >= (v - 18.78) / k_b. The sample box is therefore restricted to the operating
region of the constrained phase, 0 <= v <= 18 m/s, 0 <= z <= 150 m (worst margin
0.78 m/s at v = 18 on the boundary); at higher speed the filter is only reached with a
gap large enough for the k_b |B| term (the scenario reaches B = -5 m at
v = 16.8 m/s, where K_UB is nonempty).

Gains
-----
k_b = 0.3 1/s: on the active constraint the closing speed e = v - v_lead obeys
T_h e_dot + e = k_b |B|, |B| = |B_0| exp(-k_b t); for k_b < 1/T_h the peak deceleration is
about 0.15 e_0 (e_0 = 10 m/s: 1.5 m/s^2, inside 0.3 g; measured 1.0 m/s^2 in the
scenario), whereas k_b = 2 would need 0.36 e_0 = 3.6 m/s^2 > 0.3 g and make the QP
infeasible. Smaller k_b only slows the approach (time constant 1 / k_b).
alpha = 8, k_d = 2 (lambda = 1 1/s, the paper's): the estimate converges within a few
seconds, long before the constraint becomes active.
beta = 0.1: condition (7) beta > c1 + c2 / max(1, alpha - k_d) with the worst cases
c1 = max |d_dot| <= (f1 + 2 f2 v_max) / m * max |v_dot| = 20 / 1650 * 3.2 = 0.039 and
c2 = max |d_ddot| ~ 0.05 gives beta > 0.05, and the scenario's solution has c1 = 0.024,
c2 = 0.022 (beta > 0.028, measured); 0.1 leaves a factor 2 over the worst case.

Negative controls: only 'robust' (d_bar ||grad B|| / k_b = 1.7 m of extra gap). The
rolling resistance always decelerates the car (d_v < 0 helps B_dot <= 0), so dropping the
observer ('model' mode) is safe here, and beta = 0 converges (d drifts slowly).

Nominal law
-----------
Speed tracking u_nom = clip(k_v (v_des - v), -u_max, u_max), k_v = 0.5 1/s, v_des = 24 m/s.
"""
from pathlib import Path

import numpy as np

from rise_cbf.rise_cbf_filter.config import ConfigError, FilterConfig
from rise_cbf.rise_cbf_filter.system import SystemDescription

#: Standard gravity, m/s^2.
G0 = 9.81
#: Input bound |u| <= 0.3 g0 (Ames et al. 2014), m/s^2.
U_MAX = 0.3 * G0
#: Operating region of the bound d_bar: 0 <= v <= V_MAX_OPERATING.
V_MAX_OPERATING = 30.0
#: Gains (justified in the module docstring).
# lipschitz_d: a declared Lipschitz bound of d on S for the sampled bound (measured 0.0085 on samples of S)
CONFIG = FilterConfig(alpha=8.0, k_d=2.0, beta=0.1, d_bar=0.25, k_b=0.3, lipschitz_d=0.01)


def describe(resources: Path) -> SystemDescription:
    """The controller's description of the adaptive cruise control (see the module docstring).

    Parameters
    ----------
    resources : Path
        Folder of the description's data files (unused: it has none).

    Returns
    -------
    SystemDescription
        n = 2 states, m = 1 input, with a built-in nominal law.
    """
    def barrier(t, x, p):
        return np.array([p["headway"] * x[0] - x[1]])

    def jacobian(t, x, p):
        return np.array([[p["headway"], -1.0]])

    def drift(t, x, p):
        return np.array([0.0, p["v_lead"] - x[0]])

    def gain(t, x, p):
        return np.array([[1.0], [0.0]])

    def nominal(t, x, p):
        return np.array([min(max(p["k_v"] * (p["v_des"] - x[0]), -U_MAX), U_MAX)])

    def check_params(p):
        for key in ("v_lead", "v_des", "headway", "k_v"):
            value = p[key]
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
                raise ConfigError(key, value, "a finite number > 0")

    return SystemDescription(
        name="Acc", n=2, m=1, barrier=barrier, barrier_jacobian=jacobian, drift=drift, input_gain=gain,
        config=CONFIG, input_lower=(-U_MAX,), input_upper=(U_MAX,), nominal=nominal,
        params={"v_lead": 14.0, "v_des": 24.0, "headway": 1.8, "k_v": 0.5}, check_params=check_params,
        sample_lower=(0.0, 0.0), sample_upper=(18.0, 150.0),
        state_names=("v", "z"), input_names=("accel",), barrier_names=["headway (T_h v - z)"],
        units={"v": "m/s", "z": "m", "accel": "m/s2", "v_lead": "m/s", "v_des": "m/s", "headway": "s", "k_v": "1/s",
               "B[1]": "m"},
        ranges={"v_lead": "> 0", "v_des": "> 0", "headway": "> 0", "k_v": "> 0"},
        description="Adaptive cruise control: RISE observer of the rolling resistance + CBF-QP headway filter",
    )
