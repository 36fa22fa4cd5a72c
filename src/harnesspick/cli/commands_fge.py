"""``harnesspick fge``: Fast Graspability Evaluation on a depth image, from the command line."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from harnesspick.cli import app
from harnesspick.perception.depth_image import (
    DEFAULT_MM_PER_LEVEL,
    DEFAULT_PX_PER_MM,
    HeightMap,
    load_depth_image,
    validate_height_array,
)
from harnesspick.perception.fge import FGEConfig, HandModel, detect_grasps
from harnesspick.perception.fge_plot import save_grasp_plot


def _load(path: Path, px_per_mm: float, mm_per_level: float) -> HeightMap:
    if path.suffix.lower() == ".npy":  # a metric height map (m above the bin floor, NaN = hole)
        if not path.is_file():
            raise FileNotFoundError(f"height map not found: {path}")
        try:
            arr = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise ValueError(f"{path}: cannot read .npy height map ({e})") from e
        return HeightMap(validate_height_array(arr, str(path)), 1e-3 / px_per_mm, source=str(path))
    return load_depth_image(path, px_per_mm=px_per_mm, mm_per_level=mm_per_level)


@app.command("fge")
def fge_command(
    image: Annotated[Path, typer.Argument(
        help="8-bit depth PNG (brighter = higher), a metric 16-bit depth PNG with its metadata (as 'harnesspick bin"
        " --depth-png' writes: cropped to its bin) or .npy height map (m)")],
    n: Annotated[int, typer.Option("--n", min=1, help="number of grasps")] = 5,
    px_per_mm: Annotated[float, typer.Option(
        "--px-per-mm", help="image scale (px per mm) of an 8-bit PNG or a .npy map")] = DEFAULT_PX_PER_MM,
    mm_per_level: Annotated[float, typer.Option(
        "--mm-per-level", help="mm per grey level of an 8-bit PNG")] = DEFAULT_MM_PER_LEVEL,
    angle_step: Annotated[float, typer.Option("--angle-step", help="closing angle step (deg)")] = 22.5,
    finger_width: Annotated[float, typer.Option(help="finger width (mm)")] = 8.0,
    finger_length: Annotated[float, typer.Option(help="finger length (mm)")] = 25.0,
    opening: Annotated[float, typer.Option(help="open width between the fingers (mm)")] = 48.0,
    holes: Annotated[str | None, typer.Option(
        help="what FGE makes of pixels without depth: floor or obstacle (default: floor for a metric depth PNG, as"
        " the policy treats its camera's holes; obstacle otherwise)")] = None,
    out: Annotated[Path | None, typer.Option("--out", help="write a picture of the grasps (PNG)")] = None,
    json_out: Annotated[
        str | None, typer.Option("--json", help="write the grasps as JSON to this file ('-': stdout)")
    ] = None,
) -> None:
    """Detect ranked collision-free grasps on a depth image and print them."""
    console = Console(stderr=json_out == "-")
    try:
        hm = _load(image, px_per_mm, mm_per_level)
        hand = HandModel(finger_width=finger_width / 1e3, finger_length=finger_length / 1e3, opening=opening / 1e3)
        if holes is None:
            holes = "floor" if hm.calibration is not None else FGEConfig().holes
        config = FGEConfig(max_grasps=n, angle_step_deg=angle_step, holes=holes)  # type: ignore[arg-type]
    except (OSError, ValueError) as e:  # the same boxed usage error as every other command
        raise typer.BadParameter(str(e)) from e
    result = detect_grasps(hm, config, hand)

    table = Table(title=f"FGE on {image.name}: {result.message} ({result.timings_ms.get('total', 0):.1f} ms)")
    for col in ("rank", "u px", "v px", "angle deg", "score", "tip mm", "grasp pt mm"):
        table.add_column(col, justify="right")
    for g in result:
        table.add_row(str(g.rank + 1), f"{g.u:.0f}", f"{g.v:.0f}", f"{g.angle_deg:.1f}", f"{g.score:.3f}",
                      f"{g.tip_height * 1e3:.1f}", f"{g.height * 1e3:.1f}")
    console.print(table)
    if out is not None:
        save_grasp_plot(out, hm, result.grasps, hand,
                        title=f"FGE on {image.name}: the {len(result)} best grasps, ranked by graspability")
        console.print(f"picture written to {out}")
    if json_out is not None:
        doc = {
            "image": str(image),
            "message": result.message,
            "m_per_px": hm.m_per_px,
            "time_ms": result.timings_ms.get("total"),
            "grasps": [g.as_dict() for g in result],
        }
        text = json.dumps(doc, indent=2)
        if json_out == "-":
            sys.stdout.write(text + "\n")
        else:
            Path(json_out).write_text(text + "\n")
            console.print(f"grasps written to {json_out}")
