"""The controller presets and their constants, defined here once (controller.py and the
explore specs read them from here): the defaults ``[controller]`` and ``[trigger]`` take
from ``controller.preset``."""

from __future__ import annotations

PRESETS = ("consistent", "literal", "comfort")

#: Defaults of every controller constant, per preset. Units: o1, o2, b1, b2, g, s, l,
#: c [1/s]; delta, rho, eps [-]; sigma1 [m]; sigma2, vm [m/s]; rate_limit [m/s^2];
#: rbf centres and width [m/s]; rho_bar, phi [m/s^2].
PRESET_DEFAULTS: dict[str, dict[str, float | int]] = {
    "consistent": dict(
        o1=9.0, o2=1.2, b1=1.5, b2=1.5, g=1.2, s=8.0, l=5.0,
        sigma1=20.0, sigma2=8.0, vm=1.0, rate_limit=4.2, c=40.0, delta=0.8,
        rbf_nodes=11, rbf_v_min=-15.0, rbf_v_max=15.0, rbf_width=3.0,
        rho_bar=8.0,
    ),
    "literal": dict(
        o1=9.0, o2=1.2, b1=1.5, b2=1.5, g=1.2, s=8.0, l=5.0,
        sigma1=20.0, sigma2=300.0, vm=float("inf"), rate_limit=float("inf"), c=40.0,
        delta=0.8, rbf_nodes=11, rbf_v_min=-15.0, rbf_v_max=15.0, rbf_width=3.0,
        rho_bar=6.0,
    ),
    # consistent's equations and filter limits with softer gains and a finer trigger,
    # chosen from the explored front (docs/design-space.md): on the paper's scenario
    # every AV saves more than the paper reports, tracks within 0.02 m at the error
    # times, and the applied input's RMS jerk after 10 s is about a ninth of consistent's
    "comfort": dict(
        o1=3.2, o2=3.8, b1=1.5, b2=1.5, g=1.2, s=8.0, l=5.0,
        sigma1=20.0, sigma2=8.0, vm=1.0, rate_limit=4.2, c=40.0, delta=0.8,
        rbf_nodes=11, rbf_v_min=-15.0, rbf_v_max=15.0, rbf_width=3.0,
        rho_bar=4.5,
    ),
}

#: Defaults of the trigger's constants, per preset (rho_bar is in PRESET_DEFAULTS; a
#: rule's fixed ``threshold`` defaults to phi). Units: rho, eps [-]; phi [m/s^2].
PRESET_TRIGGER_DEFAULTS: dict[str, dict[str, float]] = {
    "consistent": dict(rho=0.01, phi=3.0, eps1=4.0, eps2=4.0),
    "literal": dict(rho=0.01, phi=3.0, eps1=4.0, eps2=4.0),
    "comfort": dict(rho=0.01, phi=0.4, eps1=3.0, eps2=3.0),
}
