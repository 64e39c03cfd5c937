"""Rotors on which a user meets the clearance chain, and the user's workflow on each.

``draw(seed)`` draws a rotor from the ranges of issue 15 within DESIGN.md's magnitudes: 20-80
blades at 16-30 mm pitch, 5-20 krpm (2-20 kHz blade passing), 0.5-2 MHz, blades spread uniformly
±0.2 mm about the nominal clearance and off their nominal positions (stagger), the pulse at a
random phase (or no pulse), a rising sensor temperature, and a sensor field of one of three
shapes (:data:`pipeline.sim.eddy_sensor.FIELDS`), most of them wider than the default.

``workflow(bench)`` does what a user does: a calibration run over a fragment of the rotor
(``calibration_scenario``), ``calibrate clearance`` on it, then the chain over the bench recording
with the calibrated rig; ``scores`` scores the chain's uncorrected and compensated readings and
the plain method against the truth. Seeds 6000-6999 are reserved for the held-out rotors of issue
15 (``recordings/scenarios/clearance_heldout_rotors.toml`` lists them with their keys: 6024-6047);
tuning used 460-479 and 6000-6023 (``python -m benchmarks.clearance_rotors --seeds 460 479``).
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline import Chunk, Pipeline
from pipeline.chains import spec
from pipeline.rig import dump_rig, parse_rig
from pipeline.sim.clearance import ClearanceScenario, simulate, write
from pipeline.sim.clearance_score import PassageScore, score_passages
from stages.clearance.chain import build

from .clearance_plain import plain_clearance

SPREAD_MM = 0.2            # the blades' clearance offsets: uniform within ±this
CAL_SAMPLES_PER_PITCH = 200  # the calibration device turns slowly enough for this many samples a pitch ...
CAL_RPM_MAX = 6000.0       # ... and at most this fast
CAL_REVOLUTIONS = 8        # revolutions per set-point (the first fifth of each moving)
FRAGMENT = 5               # blades of the calibration device's fragment
CHUNK = 65536              # samples per chunk pushed through the chain
HELDOUT_S = 0.3            # seconds of each held-out rotor
HELDOUT = Path(__file__).resolve().parents[1] / "recordings" / "scenarios" / "clearance_heldout_rotors.toml"


def draw(seed: int, duration_s: float = 0.2) -> ClearanceScenario:
    """A bench rotor from the ranges of issue 15 (see the module docstring), seed ``seed``."""
    rng = np.random.default_rng([seed, 15])
    blades = int(rng.integers(20, 81))
    lo, hi = max(5000.0, 2000.0 * 60 / blades), min(20000.0, 20000.0 * 60 / blades)
    rpm = float(rng.uniform(lo, hi))
    passing = blades * rpm / 60
    rate = next(r for r in (5e5, 1e6, 2e6) if r >= 50 * passing or r == 2e6)
    y0 = float(rng.uniform(0.6, 2.7))
    y1 = float(np.clip(y0 - rng.uniform(0.0, 0.6), 0.55, 2.75))
    field = str(rng.choice(["lorentz", "gauss_lorentz", "sech"], p=[0.4, 0.4, 0.2]))
    sensor = {"field": field, "width_per_mm": round(float(rng.uniform(0.3, 0.8)), 3)}
    if field == "lorentz":
        sensor |= {"width_mm": rng.uniform(0.9, 3.0), "tail_exponent": rng.uniform(0.55, 0.9)}
    elif field == "gauss_lorentz":
        sensor |= {"width_mm": rng.uniform(1.0, 3.0), "tail_fraction": rng.uniform(0.15, 0.5),
                   "tail_width": rng.uniform(1.5, 3.0), "tail_exponent": rng.uniform(0.6, 1.0)}
    else:
        sensor |= {"width_mm": rng.uniform(1.0, 2.5)}
    sensor = {k: round(float(v), 3) if not isinstance(v, str) else v for k, v in sensor.items()}
    return ClearanceScenario(
        seed=seed, duration_s=duration_s, rate_hz=rate, blades=blades,
        pitch_mm=round(float(rng.uniform(16.0, 30.0)), 2), pitch_error_mm=round(float(rng.uniform(0.02, 0.2)), 3),
        rpm_start=round(rpm), rpm_end=round(rpm * float(rng.uniform(0.97, 1.08))),
        clearance_start_mm=round(y0, 3), clearance_end_mm=round(y1, 3),
        closing_tau_s=round(float(rng.uniform(0.05, 0.3)), 3), blade_offset_mm=SPREAD_MM,
        offset_distribution="uniform", a_start=0.0, a_end=round(float(rng.uniform(0.02, 0.05)), 4),
        noise_codes=round(float(rng.uniform(2.0, 6.0)), 2), opr=bool(rng.random() < 0.75), sensor=sensor)


def calibration_scenario(bench: ClearanceScenario) -> ClearanceScenario:
    """The calibration run of ``bench``'s probe and rotor: a fragment of FRAGMENT blades stepped
    through 0.3-3.0 mm at nominal temperature, slow enough for CAL_SAMPLES_PER_PITCH samples a
    pitch, CAL_REVOLUTIONS revolutions per set-point."""
    rpm = min(CAL_RPM_MAX, 60 * bench.rate_hz / (CAL_SAMPLES_PER_PITCH * bench.blades))
    s = ClearanceScenario(kind="calibration", seed=bench.seed + 100_000, rate_hz=bench.rate_hz,
                          probe=bench.probe, blades=bench.blades, pitch_mm=bench.pitch_mm,
                          pitch_error_mm=bench.pitch_error_mm, rpm_start=rpm, rpm_end=rpm, a_start=0.0,
                          noise_codes=bench.noise_codes, bits=bench.bits, opr=bench.opr,
                          dwell_s=CAL_REVOLUTIONS * 60 / rpm, fragment_blades=FRAGMENT, sensor=dict(bench.sensor))
    s.duration_s = len(s.setpoints_mm) * s.dwell_s
    return s


def calibrated_rig(bench: ClearanceScenario, folder: Path) -> tuple[str, str]:
    """``rotorscope calibrate clearance`` on ``bench``'s calibration run: (the calibrated rig's
    text, the calibration's line)."""
    cal = calibration_scenario(bench)
    path = folder / f"cal{bench.seed}.mcap"
    sim = simulate(cal)
    write(sim, path)
    rig = parse_rig(sim.rig_text)
    raw = rig.raw
    updates, line = spec("clearance").calibrate(rig.probes[0], path, {})
    raw["clearance"]["probe"][0].update(updates)
    path.unlink()
    text = dump_rig(raw)
    parse_rig(text, "calibrated rig")
    return text, line


def run(sim, rig_text: str, chunk: int = CHUNK) -> tuple[dict, Pipeline]:
    """The chain of ``rig_text``'s probe over a simulated recording (without gaps) in memory,
    ``chunk`` samples at a time: outputs by signal, and the pipeline (its diagnostics)."""
    probe = parse_rig(rig_text).probes[0]
    s = sim.scenario
    pipe = Pipeline(build(probe))
    out: dict[str, list] = {}
    for k in range(0, len(sim.code), chunk):
        items = pipe.push(Chunk(probe.topic, k, s.rate_hz, sim.code[k:k + chunk], "code"))
        if probe.opr_topic:
            items += pipe.push(Chunk(probe.opr_topic, k, s.rate_hz, sim.opr[k:k + chunk], "V"))
        for it in items:
            out.setdefault(it.signal, []).append(it)
    for it in pipe.finish():
        out.setdefault(it.signal, []).append(it)
    return out, pipe


def columns(items) -> dict[str, np.ndarray]:
    return {k: np.concatenate([i.fields[k] for i in items]) for k in items[0].fields}


@dataclass
class Result:
    """One rotor through the workflow."""

    scenario: ClearanceScenario
    corrected: PassageScore      # /passages: the compensated clearance
    uncorrected: PassageScore    # /uncorrected
    plain: PassageScore          # the plain method on the same passages
    after: int                   # truth passages after the first revolution ...
    matched: int                 # ... matched by a passage
    numbered: int                # ... numbered
    valued: int                  # ... with a finite clearance
    diagnostics: list
    calibration: str
    floor: PassageScore | None = None   # the same rotor with equal blades at nominal positions


def scores(sim, out: dict, rig_text: str, diagnostics: list, line: str) -> Result:
    s = sim.scenario
    probe = parse_rig(rig_text).probes[0]
    res = columns(out[f"/clearance/{probe.name}/passages"])
    unc = columns(out[f"/clearance/{probe.name}/uncorrected"])
    cor = score_passages(res, sim.truth, s.blades)
    plain = dict(res, clearance_mm=plain_clearance(sim.code, res["index"], probe))
    after = sim.truth["t_s"][cor.truth_index] > 60.0 / s.rpm_start
    numbered = res["blade"][cor.result_index] >= 0
    valued = np.isfinite(cor.error_mm)
    return Result(s, cor, score_passages(unc, sim.truth, s.blades), score_passages(plain, sim.truth, s.blades),
                  int(np.sum(sim.truth["t_s"] > 60.0 / s.rpm_start)), int(after.sum()),
                  int((after & numbered).sum()), int((after & valued).sum()), diagnostics, line)


def workflow(bench: ClearanceScenario, floor: bool = False) -> Result:
    """Calibrate over a fragment, then run the chain over ``bench`` with that rig, scored; with
    ``floor``, also over :func:`noise_floor` of it."""
    with tempfile.TemporaryDirectory() as tmp:
        rig_text, line = calibrated_rig(bench, Path(tmp))
    sim = simulate(bench)
    out, pipe = run(sim, rig_text)
    r = scores(sim, out, rig_text, pipe.diagnostics, line)
    if floor:
        sim = simulate(noise_floor(bench))
        out, pipe = run(sim, rig_text)
        r.floor = scores(sim, out, rig_text, pipe.diagnostics, line).corrected
    return r


def row(r: Result) -> str:
    """A markdown row: the rotor, matched/numbered/valued after the first revolution, and RMS /
    mean / per-blade std (µm) compensated, uncorrected and plain."""
    s = r.scenario
    f = s.sensor
    field = f"{f['field']} w{f['width_mm']:g}" + (f" p{f['tail_exponent']:g}" if "tail_exponent" in f else "")

    def fig(x: PassageScore) -> str:
        return f"{x.rms_um:.1f} / {x.mean_um:+.1f} / {x.blade_std_um:.1f}"
    return (f"| {s.seed} | {s.blades} × {s.pitch_mm:g} | {s.blades * s.rpm_start / 60e3:.1f} | {s.rate_hz / 1e6:g} "
            f"| {s.clearance_start_mm:g} → {s.clearance_end_mm:g} | {field} | {'yes' if s.opr else 'no'} "
            f"| {r.after}/{r.matched}/{r.numbered}/{r.valued} | {r.corrected.slips} | {fig(r.corrected)} "
            f"| {fig(r.uncorrected)} | {fig(r.plain)} |" + (f" {r.floor.rms_um:.1f} |" if r.floor else ""))


HEADER = ("| seed | blades × pitch mm | passing kHz | MHz | clearance mm | field | pulse | after 1st rev: "
          "truth/matched/numbered/valued | slips | compensated RMS / mean / blade std µm | uncorrected | plain |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|---|")


def noise_floor(bench: ClearanceScenario) -> ClearanceScenario:
    """``bench`` with equal blades at their nominal positions: what the chain reads there is
    the noise of the signal (and the calibration's error), no neighbour's influence."""
    return dataclasses.replace(bench, blade_offset_mm=0.0, pitch_error_mm=0.0)


def heldout() -> dict[int, ClearanceScenario]:
    """The held-out rotors of ``recordings/scenarios/clearance_heldout_rotors.toml``."""
    with open(HELDOUT, "rb") as f:
        return {int(seed): ClearanceScenario.from_dict(dict(kw, seed=int(seed)), str(HELDOUT))
                for seed, kw in tomllib.load(f).items()}


def heldout_toml(seeds: range, duration_s: float) -> str:
    """The held-out rotors of ``seeds`` as scenario tables (every key written out)."""
    head = ("# Held-out rotors of issue 15 (seeds 6000-6999 reserved): drawn by benchmarks.clearance_rotors.draw\n"
            "# and written out key by key. Scored only by tests/test_clearance_heldout.py and the report;\n"
            "# never looked at while tuning (tuning: seeds 460-479 and 6000-6023 of the same draw).\n")
    parts = []
    for seed in seeds:
        d = dataclasses.asdict(draw(seed, duration_s))
        keep = {k: v for k, v in d.items() if k not in ("seed", "setpoints_mm", "kind", "gaps_s", "broken_blades")}
        parts.append(dump_rig({str(seed): keep}))
    return head + "\n".join(parts)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", nargs=2, type=int, default=[460, 479], metavar=("FIRST", "LAST"))
    ap.add_argument("--write-heldout", type=Path, metavar="TOML",
                    help="write the rotors of --seeds (0.3 s each) as scenario tables instead")
    ap.add_argument("--heldout", action="store_true", help="the held-out rotors (with their noise floor)")
    args = ap.parse_args(argv)
    seeds = range(args.seeds[0], args.seeds[1] + 1)
    if args.write_heldout:
        args.write_heldout.write_text(heldout_toml(seeds, HELDOUT_S))
        return 0
    rotors = heldout() if args.heldout else {seed: draw(seed) for seed in seeds}
    print(HEADER)
    results = [workflow(bench, floor=args.heldout) for bench in rotors.values()]
    for r in results:
        print(row(r), flush=True)
    print(summary(results))
    return 0


def summary(results: list[Result]) -> str:
    """Medians over the rotors (µm), and the worst."""
    def med(get):
        return np.median([get(r) for r in results])
    c = [r.corrected for r in results]
    return (f"medians: compensated RMS {med(lambda r: r.corrected.rms_um):.1f}, |mean| "
            f"{med(lambda r: abs(r.corrected.mean_um)):.2f}, per-blade {med(lambda r: r.corrected.blade_std_um):.2f}; "
            f"uncorrected {med(lambda r: r.uncorrected.rms_um):.1f} / {med(lambda r: abs(r.uncorrected.mean_um)):.2f}"
            f" / {med(lambda r: r.uncorrected.blade_std_um):.2f}; plain {med(lambda r: r.plain.rms_um):.1f} / "
            f"{med(lambda r: abs(r.plain.mean_um)):.1f} / {med(lambda r: r.plain.blade_std_um):.2f}. "
            f"Worst: RMS {max(x.rms_um for x in c):.1f}, |mean| {max(abs(x.mean_um) for x in c):.2f}, "
            f"per-blade {max(x.blade_std_um for x in c):.2f}")


if __name__ == "__main__":
    raise SystemExit(main())
