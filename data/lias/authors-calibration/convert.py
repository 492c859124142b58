#!/usr/bin/env python3
"""Write calibration.csv from the authors' bias.xlsx, slope.xlsx and sigma.xlsx.

Each workbook holds one column of 24 numbers, tag-major (index 8 * tag + anchor),
as `Dynamic_Experiment/1_Calibration/Calibration.mlx` writes them: the measured
range is (1 + slope) * d + bias, and sigma is the standard deviation of the
ranges while the trolley stands still. Standard library only.
"""
import pathlib
import xml.etree.ElementTree as ET
import zipfile

HERE = pathlib.Path(__file__).resolve().parent
NS = {"s": "http://schemas.openxmlformats.org/spreadsheetml/2006/main"}


def column(name):
    with zipfile.ZipFile(HERE / f"{name}.xlsx") as z:
        sheet = ET.fromstring(z.read("xl/worksheets/sheet1.xml"))
    values = [float(v.text) for v in sheet.iterfind(".//s:c/s:v", NS)]
    if len(values) != 24:
        raise SystemExit(f"{name}.xlsx: expected 24 values, found {len(values)}")
    return values


def main():
    cols = {n: column(n) for n in ("bias", "slope", "sigma")}
    lines = ["tag,anchor,bias_m,slope,sigma_m"]
    for i in range(24):
        lines.append(f"{i // 8},{i % 8},{cols['bias'][i]!r},{cols['slope'][i]!r},{cols['sigma'][i]!r}")
    (HERE / "calibration.csv").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
