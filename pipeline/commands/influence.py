"""Seed 001's influence functions from the sensor model: neighbour blades, blade and sensor
temperature, axial shift, against clearance, for the idealised and the real circuit."""

from __future__ import annotations

from pathlib import Path

NAME = "influence"
GROUP = None
HELP = "influence functions of the disturbing factors on the code difference (table + plot)"


def add_arguments(p) -> None:
    p.add_argument("--out-dir", type=Path, default=Path("."), help="folder for influence.csv and influence.png")


def paths(args):
    """Writes influence.csv and influence.png into the folder."""
    from ..paths import Output
    files = [Output(args.out_dir / f"influence.{ext}", "--out-dir") for ext in ("csv", "png")]
    return [], [Output(args.out_dir, "--out-dir", folder=True), *(files if args.out_dir.is_dir() else [])]


def run(args) -> int:
    from ..errors import UserError
    from ..sim.eddy_sensor import EddySensor
    from ..sim.influence import format_table, influence_table, plot, write_csv

    try:
        args.out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"{args.out_dir}: cannot create: {e.strerror}") from None
    sensor = EddySensor()
    cols = influence_table(sensor)
    print(format_table(cols, sensor))
    write_csv(cols, args.out_dir / "influence.csv")
    plot(cols, args.out_dir / "influence.png")
    print(f"\nwrote {args.out_dir / 'influence.csv'} and {args.out_dir / 'influence.png'}")
    return 0
