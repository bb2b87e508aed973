"""Write the OpenACC extracts shipped in mpc_acc/data/openacc/ from the published CSVs.

    python scripts/make_openacc_extracts.py /path/to/openacc [--out mpc_acc/data/openacc]

Kept: the five metadata lines and the columns Time, Speedk, IVSk and Driverk, every
row, in the original order. Cut: positions (E, N, U, Lat, Lon, Alt) and velocity
components (VE, VN, VU). Converted: numbers rounded to 4 decimals (0.1 mm, 0.1 mm/s:
far below the GNSS noise); empty cells stay empty.
"""

from __future__ import annotations

import argparse
import csv
import re
from pathlib import Path

RUNS = {
    "Vicolungo/JRC-VC_280219_part3.csv": "vicolungo_280219_part3.csv",
    "ZalaZone/dynamic_part4.csv": "zalazone_dynamic_part4.csv",
    "Casale/part3.csv": "casale_part3.csv",
}
KEEP = re.compile(r"^(Time|Speed\d+|IVS\d+|Driver\d+)$")


def _cell(x: str) -> str:
    x = x.strip()
    try:
        return f"{float(x):.4f}".rstrip("0").rstrip(".") if x else ""
    except ValueError:
        return x


def extract(src: Path, dst: Path) -> None:
    with src.open(newline="", encoding="utf-8-sig") as fh:
        rows = list(csv.reader(fh))
    meta = [[c for c in r if c.strip()] for r in rows[:5]]
    header = rows[5]
    cols = [i for i, h in enumerate(header) if KEEP.match(h.strip())]
    with dst.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerows(meta)
        w.writerow([header[i] for i in cols])
        for r in rows[6:]:
            w.writerow([_cell(r[i]) if i < len(r) else "" for i in cols])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("openacc", type=Path, help="folder of the published OpenACC runs")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "mpc_acc/data/openacc")
    args = ap.parse_args()
    for src, name in RUNS.items():
        extract(args.openacc / src, args.out / name)
        print(f"wrote {args.out / name} ({(args.out / name).stat().st_size / 1e3:.0f} kB)")


if __name__ == "__main__":
    main()
