"""A family of simulated bridge sites drawn from seeds (issue 13): bridges the method was never tuned on.

- params.py      the knobs drawn from a seed (the distribution, in its docstring)
- ground.py      natural ground: valley, channel, cross slope
- design.py      the parametric bridge: elements as convex pieces and as design meshes
- sequence.py    pours drawn from the precedence (staged halves, lifts, segments), planned and actual;
                 earthwork, falsework, railings and the scan dates that follow from them
- terrain.py     the ground of a date: formation, haul roads, pits, sub-grade and flush fill
- clutter.py     spoil piles, vehicles and equipment, vegetation (positions)
- site.py        the as-built scene of a date (meshes with categories)
- scanning.py    drive lines and the ray casting of a date's passes (the demo's lidar)
- visibility.py  how much of each element the site screened from the drives (for the truth)
- truth.py       true POC, one category per cell, schedule and precedence tables, issue 13's patterns
- project.py     writes a project folder plus truth/ (byte-identical for a seed)
- sets.py        the development and held-out seed sets
"""

from .project import GENERATOR_VERSION, FamilySite, family_site, generate_family_project, site_truth, write_project
from .sets import DEV_SEEDS, HELDOUT_SEEDS, SETS
from .truth import CATEGORIES, PATTERNS, patterns_present

__all__ = [
    "CATEGORIES",
    "DEV_SEEDS",
    "GENERATOR_VERSION",
    "HELDOUT_SEEDS",
    "PATTERNS",
    "SETS",
    "FamilySite",
    "family_site",
    "generate_family_project",
    "patterns_present",
    "site_truth",
    "write_project",
]
