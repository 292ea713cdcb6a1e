"""The Generalized Voronoi Graph: extraction from an occupancy grid, the typed graph, JSON I/O."""

from hsslam.gvg.extract import GVGParams, extract_gvg
from hsslam.gvg.graph import GVG, GVGEdge, GVGNode, NodeType, Slot
from hsslam.gvg.io import load_gvg_json, save_gvg_json

__all__ = [
    "GVG",
    "GVGEdge",
    "GVGNode",
    "GVGParams",
    "NodeType",
    "Slot",
    "extract_gvg",
    "load_gvg_json",
    "save_gvg_json",
]
