"""Seed 001's influence functions of the disturbing factors on the code difference ΔC.

Each function is ``δC = (ΔC with the factor - ΔC without it)/ΔC_ymax · 100 %`` with
``ΔC = C_II - C_I`` (eq. 9) and ``ΔC_ymax = K·(ΔL_y(0.5) - ΔL_y(2.5))/L0`` the largest change of
the idealised code over the clearance range, for the idealised circuit (eq. 6/8: eq. 13, 23, 33)
and the real one (eq. 5/7: eq. 16, 26 and their ΔC_x·D_I form), computed from the sensor model
exactly instead of through the seed's first-order expansions. Sensor temperature is in the table
too: zero in the idealised circuit, the under-compensation of the real one.
"""

from __future__ import annotations

import numpy as np

from .eddy_sensor import EddySensor

PITCHES_MM = (18.0, 24.0, 30.0)
BLADES = 60
BLADE_TEMP_RISE_K = 500.0
AXIAL_SHIFTS_MM = (-3.0, 3.0)
SENSOR_TEMP_A = 0.05
Y_MM = np.round(np.arange(0.5, 2.5001, 0.1), 3)


def _delta_c(sensor: EddySensor, real: bool, a, l_i, l_ii):
    code = sensor.code if real else sensor.ideal_code
    return code(a, l_ii) - code(a, l_i)


def delta_c_ymax(sensor: EddySensor) -> float:
    """ΔC_ymax of the idealised circuit over 0.5-2.5 mm (the seed's normaliser)."""
    return float(sensor.gain_codes * (sensor.coupling(0.0, 0.5) - sensor.coupling(0.0, 2.5)))


def influence_table(sensor: EddySensor | None = None, y_mm=Y_MM, blades: int = BLADES) -> dict[str, np.ndarray]:
    """Columns ``y_mm`` and ``<factor>_<ideal|real>`` in percent of ΔC_ymax."""
    s = sensor or EddySensor()
    y = np.asarray(y_mm, float)
    norm = delta_c_ymax(s) / 100.0
    cols: dict[str, np.ndarray] = {"y_mm": y}
    heat = s.blade_factor(blade_temp_rise_k=BLADE_TEMP_RISE_K)
    for real in (False, True):
        kind = "real" if real else "ideal"
        alone = _delta_c(s, real, 0.0, s.rotor_l(y, 1.0, blades, "I", neighbours=False), 0.0)
        for pz in PITCHES_MM:
            tag = f"{pz:g}mm"

            def dc(f_own=1.0, f_nb=1.0):
                li = s.rotor_l(y, pz, blades, "I", factor=f_own, neighbour_factor=f_nb)
                lii = s.rotor_l(y, pz, blades, "II", factor=f_nb)
                return _delta_c(s, real, 0.0, li, lii)

            cold = dc()
            cols[f"neighbours_{tag}_{kind}"] = (cold - alone) / norm                 # eq. 13 / 16
            cols[f"blade_temp_all_{tag}_{kind}"] = (dc(heat, heat) - cold) / norm    # eq. 23 / 26
            cols[f"blade_temp_own_{tag}_{kind}"] = (dc(heat, 1.0) - cold) / norm
            cols[f"blade_temp_neighbours_{tag}_{kind}"] = (dc(1.0, heat) - cold) / norm
        for x in AXIAL_SHIFTS_MM:                                                  # eq. 33
            li = s.rotor_l(y, 1.0, blades, "I", neighbours=False, factor=s.blade_factor(axial_shift_mm=x))
            cols[f"axial_{x:+g}mm_{kind}"] = (_delta_c(s, real, 0.0, li, 0.0) - alone) / norm
        li = s.rotor_l(y, 1.0, blades, "I", neighbours=False)
        cols[f"sensor_temp_a{SENSOR_TEMP_A:g}_{kind}"] = (
            _delta_c(s, real, SENSOR_TEMP_A, li, 0.0) - alone) / norm
    return cols


def write_csv(cols: dict[str, np.ndarray], path) -> None:
    names = list(cols)
    with open(path, "w") as f:
        f.write(",".join(names) + "\n")
        for row in zip(*cols.values()):
            f.write(",".join(f"{v:.6g}" for v in row) + "\n")


def format_table(cols: dict[str, np.ndarray], sensor: EddySensor) -> str:
    """A readable summary: the seed's numbers at y = 0.5 mm and 2.5 mm, ideal and real."""
    d = sensor.ld_over_l0
    lines = [f"1/(1 - d) = {1 / (1 - d):.4f}   (d = L_d*/L0 = {d:.5f}, ΔL_y(0.3 mm)/L0)",
             f"ΔC_ymax = {delta_c_ymax(sensor):.1f} codes (idealised, 0.5-2.5 mm)",
             "",
             f"{'influence function (% of ΔC_ymax)':44s} {'y=0.5 ideal':>11s} {'real':>8s} "
             f"{'y=2.5 ideal':>11s} {'real':>8s} {'max|real-ideal|':>15s}"]
    y = cols["y_mm"]
    i05, i25 = int(np.argmin(abs(y - 0.5))), int(np.argmin(abs(y - 2.5)))
    for name in cols:
        if not name.endswith("_ideal"):
            continue
        base = name[: -len("_ideal")]
        ide, rea = cols[name], cols[base + "_real"]
        lines.append(f"{base:44s} {ide[i05]:11.3f} {rea[i05]:8.3f} {ide[i25]:11.3f} {rea[i25]:8.3f} "
                     f"{np.max(abs(rea - ide)):15.3f}")
    return "\n".join(lines)


def plot(cols: dict[str, np.ndarray], path) -> None:
    """Four panels after seed figs. 2-4: neighbours, blade temperature, axial shift, sensor temperature."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    y = cols["y_mm"]
    fig, axes = plt.subplots(2, 2, figsize=(11, 8), constrained_layout=True)
    colors = dict(zip(PITCHES_MM, ("C0", "C1", "C2")))
    panels = [
        (axes[0, 0], "neighbour blades (eq. 13 / 16)", [f"neighbours_{p:g}mm" for p in PITCHES_MM]),
        (axes[0, 1], f"blade temperature +{BLADE_TEMP_RISE_K:g} K (eq. 23 / 26)",
         [f"blade_temp_all_{p:g}mm" for p in PITCHES_MM] + ["blade_temp_own_24mm", "blade_temp_neighbours_18mm"]),
        (axes[1, 0], "axial shift (eq. 33)", [f"axial_{x:+g}mm" for x in AXIAL_SHIFTS_MM]),
        (axes[1, 1], f"sensor temperature a = {SENSOR_TEMP_A:g} (under-compensation)",
         [f"sensor_temp_a{SENSOR_TEMP_A:g}"]),
    ]
    for ax, title, bases in panels:
        for k, base in enumerate(bases):
            c = next((colors[p] for p in PITCHES_MM if f"_{p:g}mm" in base and "temp_all" in base
                      or base == f"neighbours_{p:g}mm"), f"C{3 + k}")
            ax.plot(y, cols[base + "_ideal"], "-", color=c, label=f"{base} (ideal)")
            ax.plot(y, cols[base + "_real"], "--", color=c, label=f"{base} (real)")
        ax.set_title(title)
        ax.set_xlabel("clearance y, mm")
        ax.set_ylabel("δC, % of ΔC_ymax")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("Influence functions of the eddy-current sensor model (solid: idealised circuit, dashed: real)")
    fig.savefig(path, dpi=110)
    plt.close(fig)
