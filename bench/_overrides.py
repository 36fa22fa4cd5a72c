"""``key=value`` command-line overrides shared by the benchmarks (``--set``, ``--fill``, ``--shape``)."""

from __future__ import annotations

import argparse


def parse_override(text: str) -> tuple[str, object]:
    """``key=value`` -> (key, value): a float, a bool (true/false), or a tuple of floats (comma-separated)."""
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"an override is key=value, got {text!r}")
    k, v = text.split("=", 1)
    if v.lower() in ("true", "false"):
        return k, v.lower() == "true"
    try:
        return k, tuple(float(x) for x in v.split(",")) if "," in v else float(v)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"override {k}: {v!r} is not a number, a bool or a tuple") from e
