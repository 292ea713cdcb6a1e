"""ROS map_server maps: ``map.yaml`` plus a PGM or PNG image.

The yaml keys follow the ROS map_server: ``image`` (path relative to the yaml), ``resolution``
(m/cell), ``origin`` ([x, y, yaw] of the lower-left pixel), ``negate`` (0/1),
``occupied_thresh`` and ``free_thresh`` (in [0, 1]) and an optional ``mode``:

- ``trinary`` (default): ``p = (255 - v) / 255`` (or ``v / 255`` when negated); ``p >
  occupied_thresh`` is occupied, ``p < free_thresh`` free, anything else unknown.
- ``scale``: as trinary for the two ends; the graded cells in between (and transparent pixels)
  are unknown here, since hsslam's grid has three classes and an uncertain cell must never be
  taken for free space.
- ``raw``: the pixel value is the occupancy in percent: ``v <= 100 * free_thresh`` free,
  ``100 * occupied_thresh <= v <= 100`` occupied, others (255 included) unknown.

The image's row 0 is the top of the map; the grid's row 0 is the bottom.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from PIL import Image, UnidentifiedImageError

from hsslam.errors import MapError
from hsslam.safeio import load_yaml, open_regular
from hsslam.world.grid import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    OccupancyGrid,
    check_origin,
    check_resolution,
)

#: Default largest grid :func:`load_map` accepts (cells); pass ``max_cells`` to change it.
DEFAULT_MAX_CELLS: int = 60_000_000

_MODES = ("trinary", "scale", "raw")

# Pixel values written by save_map, as ROS map_saver writes them.
_PIX_FREE, _PIX_OCC, _PIX_UNKNOWN = 254, 0, 205


def _field(meta: dict[str, Any], key: str, path: Path, default: Any = ...) -> Any:
    if key not in meta:
        if default is ...:
            raise MapError(f"{path}: missing field '{key}'")
        return default
    return meta[key]


def _number(meta: dict[str, Any], key: str, path: Path, default: Any = ...) -> float:
    value = _field(meta, key, path, default)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise MapError(f"{path}: field '{key}' must be a number, got {value!r}")
    if not np.isfinite(value):
        raise MapError(f"{path}: field '{key}' must be finite, got {value!r}")
    return float(value)


def _read_meta(path: Path) -> dict[str, Any]:
    meta = load_yaml(path, MapError, "map yaml")
    if not isinstance(meta, dict):
        raise MapError(f"{path}: expected a mapping of map_server keys, got {type(meta).__name__}")
    return meta


def map_image_path(path: str | Path) -> Path:
    """The image file a ``map.yaml`` names (resolved against the yaml's folder)."""
    path = Path(path)
    image_name = _field(_read_meta(path), "image", path)
    if not isinstance(image_name, str) or not image_name:
        raise MapError(f"{path}: field 'image' must be a file name, got {image_name!r}")
    image = (path.parent / image_name).resolve()
    if not image.is_file():
        raise MapError(f"{path}: field 'image': file '{image.name}' not found")
    return image


def load_map(path: str | Path, *, max_cells: int = DEFAULT_MAX_CELLS) -> OccupancyGrid:
    """Load a ROS map_server map.

    Parameters
    ----------
    path
        The ``map.yaml`` file.
    max_cells
        Refuse images with more pixels than this (guards memory on a wrong file).

    Raises
    ------
    MapError
        With the file, the field and the value, for every malformed input, and when the map has
        no free cell.
    """
    path = Path(path)
    meta = _read_meta(path)
    image_name = _field(meta, "image", path)
    if not isinstance(image_name, str) or not image_name:
        raise MapError(f"{path}: field 'image' must be a file name, got {image_name!r}")
    resolution = check_resolution(_number(meta, "resolution", path), str(path))
    origin = _field(meta, "origin", path)
    if (
        not isinstance(origin, list | tuple)
        or len(origin) != 3
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in origin)
    ):
        raise MapError(f"{path}: field 'origin' must be [x, y, yaw] numbers, got {origin!r:.60}")
    origin = check_origin(origin, str(path))
    negate = _field(meta, "negate", path, 0)
    if negate not in (0, 1, True, False):
        raise MapError(f"{path}: field 'negate' must be 0 or 1, got {negate!r}")
    occ_th = _number(meta, "occupied_thresh", path, 0.65)
    free_th = _number(meta, "free_thresh", path, 0.196)
    for key, value in (("occupied_thresh", occ_th), ("free_thresh", free_th)):
        if not 0.0 <= value <= 1.0:
            raise MapError(f"{path}: field '{key}' must be in [0, 1], got {value}")
    if free_th > occ_th:
        raise MapError(
            f"{path}: field 'free_thresh' ({free_th}) must not exceed 'occupied_thresh' ({occ_th})"
        )
    mode = _field(meta, "mode", path, "trinary")
    if mode not in _MODES:
        raise MapError(f"{path}: field 'mode' must be one of {', '.join(_MODES)}, got {mode!r}")

    image_path = (path.parent / image_name).resolve()
    pixels, alpha = _read_image(image_path, path, max_cells)
    cells = _classify(pixels, alpha, mode, bool(negate), occ_th, free_th)
    if not (cells == FREE).any():
        raise MapError(f"{path}: map has no free cells (image '{image_name}', mode {mode})")
    return OccupancyGrid(np.flipud(cells), resolution, origin)


def _read_image(
    image_path: Path, yaml_path: Path, max_cells: int
) -> tuple[np.ndarray, np.ndarray | None]:
    if not image_path.exists():
        raise MapError(f"{yaml_path}: field 'image': file '{image_path.name}' not found")
    try:
        with warnings.catch_warnings():
            # Pillow warns past its own pixel limit; max_cells below is the check (a warning
            # would be a second line on stderr).
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            f = open_regular(image_path, MapError, "map image")
            with f, Image.open(f) as img:
                width, height = img.size
                if width * height > max_cells:
                    raise MapError(
                        f"{image_path}: {width} x {height} = {width * height} cells exceeds the "
                        f"limit of {max_cells} cells (max_cells)"
                    )
                img.load()
                alpha = None
                if img.mode in ("RGBA", "LA", "PA"):
                    alpha = np.asarray(img.getchannel("A"), dtype=np.uint8)
                if img.mode in ("I", "I;16", "I;16B", "I;16L", "F"):
                    raise MapError(f"{image_path}: image mode {img.mode} is not an 8-bit map image")
                # "1" (bilevel) reads as booleans 0/1 (all black on the 0-255 scale): widen it.
                converted = {"P": "RGB", "1": "L"}.get(img.mode)
                pixels = np.asarray(img.convert(converted) if converted else img)
    except Image.DecompressionBombError:
        # Pillow refuses an image past twice its own pixel limit while opening it, before
        # our check above can see its size: the same refusal, in our words.
        raise MapError(
            f"{image_path}: the image header's size exceeds the limit of {max_cells} cells "
            "(max_cells); refused before reading it"
        ) from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise MapError(f"{image_path}: not a readable image ({str(exc)[:80]})") from None
    if pixels.ndim == 3:
        # ROS averages the colour channels.
        pixels = pixels[..., :3].astype(np.float64).mean(axis=2)
    return pixels.astype(np.float64), alpha


def _classify(
    pixels: np.ndarray,
    alpha: np.ndarray | None,
    mode: str,
    negate: bool,
    occ_th: float,
    free_th: float,
) -> np.ndarray:
    cells = np.full(pixels.shape, UNKNOWN, dtype=np.int8)
    if mode == "raw":
        cells[pixels <= 100.0 * free_th] = FREE
        cells[(pixels >= 100.0 * occ_th) & (pixels <= 100.0)] = OCCUPIED
        return cells
    p = pixels / 255.0 if negate else (255.0 - pixels) / 255.0
    cells[p > occ_th] = OCCUPIED
    cells[p < free_th] = FREE
    if mode == "scale" and alpha is not None:
        cells[alpha < 255] = UNKNOWN
    return cells


def save_map(grid: OccupancyGrid, path: str | Path, *, image: str | None = None) -> Path:
    """Write ``grid`` as a ROS map_server map (trinary PGM, as ROS map_saver writes).

    Parameters
    ----------
    grid
        The grid to write.
    path
        The ``map.yaml`` to write; the image goes beside it.
    image
        The image file name (``.pgm`` or ``.png``); default: the yaml's stem with ``.pgm``.

    Returns
    -------
    Path
        The yaml path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    image = image or path.with_suffix(".pgm").name
    pixels = np.full(grid.shape, _PIX_UNKNOWN, dtype=np.uint8)
    pixels[grid.cells == FREE] = _PIX_FREE
    pixels[grid.cells == OCCUPIED] = _PIX_OCC
    Image.fromarray(np.flipud(pixels), mode="L").save(path.parent / image)
    meta = {
        "image": image,
        "mode": "trinary",
        "resolution": float(grid.resolution),
        "origin": [float(v) for v in grid.origin],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }
    path.write_text(yaml.safe_dump(meta, sort_keys=False))
    return path
