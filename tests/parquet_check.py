#!/usr/bin/env python3
"""The Parquet files of `twin estimate` and `twin run --trace-format parquet`
read back by independent readers (pyarrow, pandas): the same columns, types,
units and values bit for bit as the CSV files, on a 200 000-row recording
(several of `twin estimate`'s internal chunks), with CSV and with Parquet inputs.

Usage: python3 tests/parquet_check.py target/release/twin
Needs: pip install pyarrow pandas
"""
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

ROWS = 200_000


def sh(*args):
    subprocess.run([str(a) for a in args], check=True, stdout=subprocess.DEVNULL)


def same_table(csv_path: Path, parquet_path: Path) -> int:
    """Compare a CSV and a Parquet table column by column, floats by their bits."""
    table = pq.read_table(parquet_path)
    # Every CSV field as text, each float parsed by Python's correctly
    # rounded float() (no reliance on a CSV parser's float precision).
    text = pd.read_csv(csv_path, dtype=str, keep_default_na=False)
    csv = pd.DataFrame({
        c: text[c] if c == "kind" else
        pd.Series([float(v) if v != "" else np.nan for v in text[c]], dtype=np.float64)
        for c in text.columns
    })
    names = table.schema.names
    assert names == list(csv.columns), (parquet_path, names, list(csv.columns))
    assert table.num_rows == len(csv), (parquet_path, table.num_rows, len(csv))
    pdf = table.to_pandas()
    for name in names:
        field = table.schema.field(name)
        a, b = pdf[name], csv[name]
        if pa.types.is_floating(field.type):
            x = a.to_numpy(dtype=np.float64, na_value=np.nan)
            y = b.to_numpy(dtype=np.float64, na_value=np.nan)
            # Nulls (empty CSV fields) read as NaN on both sides; the rest bit for bit.
            assert np.array_equal(x.view(np.uint64), y.view(np.uint64)), (parquet_path, name)
            unit = (field.metadata or {}).get(b"unit")
            assert unit, (parquet_path, name, "no unit metadata")
        elif pa.types.is_integer(field.type):
            x = a.to_numpy(dtype=np.float64, na_value=np.nan)  # nulls -> NaN
            y = b.to_numpy(dtype=np.float64, na_value=np.nan)
            if name == "tick":
                assert a.dtype == np.uint64 and not a.isna().any(), (parquet_path, a.dtype)
                ticks = np.array([int(v) for v in text[name]], dtype=np.uint64)
                assert np.array_equal(a.to_numpy(), ticks), parquet_path
            assert np.array_equal(x, y, equal_nan=True), (parquet_path, name)
        else:
            assert list(a) == list(b), (parquet_path, name)
    return table.num_rows


def main():
    twin = Path(sys.argv[1]).resolve()
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        sh(twin, "lab-recording", "--rows", ROWS, "--out", t / "rec")
        sh(twin, "lab-recording", "--rows", ROWS, "--out", t / "rec_pq", "--format", "parquet")
        # The Parquet recording holds the CSV recording's values.
        for name in ["analog", "events"]:
            same_table(t / "rec" / f"{name}.csv", t / "rec_pq" / f"{name}.parquet")
        rec = t / "rec"
        sh(twin, "estimate", "--analog", rec / "analog.csv", "--events", rec / "events.csv",
           "--model", rec / "model.toml", "--out", t / "csv")
        for inputs, comp in [("rec", "snappy"), ("rec_pq", "zstd")]:
            ext = "csv" if inputs == "rec" else "parquet"
            r = t / inputs
            out = t / f"pq_{inputs}"
            sh(twin, "estimate", "--analog", r / f"analog.{ext}", "--events", r / f"events.{ext}",
               "--model", rec / "model.toml", "--out", out, "--format", "parquet",
               "--compression", comp)
            nodes = same_table(t / "csv" / "trace.csv", out / "trace.parquet")
            rates = same_table(t / "csv" / "rates.csv", out / "rates.parquet")
            assert rates == ROWS - 1, rates
            assert nodes > 3 * 65536, nodes
            print(f"twin estimate ({inputs}, {comp}): trace {nodes} rows, rates {rates} rows "
                  "bit-identical to the CSV")
        # twin run: the traces as Parquet.
        common = ["run", "scenes/paper/table1.toml", "--no-record", "--seeds", "1",
                  "--set", "metrics.cycles=30", "--set", "metrics.averaged_cycles=10"]
        sh(twin, *common, "--out", t / "run_csv")
        sh(twin, *common, "--out", t / "run_pq", "--trace-format", "parquet")
        compared = 0
        for csv_path in sorted((t / "run_csv").glob("*/trace*.csv")):
            rel = csv_path.relative_to(t / "run_csv").with_suffix(".parquet")
            same_table(csv_path, t / "run_pq" / rel)
            compared += 1
        assert compared >= 4, compared
        print(f"twin run --trace-format parquet: {compared} traces bit-identical to the CSV")
    print("parquet check: ok")


if __name__ == "__main__":
    main()
