"""Built-in demo: a Truax-Creek-like bridge (SPR 811) under construction, scanned by a simulated mobile lidar.

- bridge.py    the design model (12 elements, two layouts)
- timeline.py  the nine scan dates, true built state per date, schedule (Table 5.4), precedence
- scene.py     the as-built scene per date: built parts, formwork, terrain/earthwork, road, vehicle, railing
- lidar.py     spinning 64-beam scanner ray cast with open3d
- georef.py    design -> scan CRS, per-date drift
- demo.py      writes a complete project folder plus truth/
- family/      a family of bridges drawn from seeds, with the development and held-out sets (issue 13)
"""

from .bridge import ELEMENT_NAMES, LAYOUTS, BridgeLayout, design_elements
from .demo import PRESETS, generate_demo_project
from .lidar import CATEGORY_CODES, ScannerConfig
from .timeline import DATES, precedence_pairs, schedule_table, truth_table

__all__ = [
    "CATEGORY_CODES",
    "DATES",
    "ELEMENT_NAMES",
    "LAYOUTS",
    "PRESETS",
    "BridgeLayout",
    "ScannerConfig",
    "design_elements",
    "generate_demo_project",
    "precedence_pairs",
    "schedule_table",
    "truth_table",
]
