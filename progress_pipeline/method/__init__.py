"""The report's method, one pure module per step: numpy arrays and small dataclasses in and out.

sampling      step 1  virtual point cloud from the design meshes
coarse        step 2  absolute orientation from control point pairs (Horn)
matching      step 3  nearest-neighbour matching within the threshold
icp           step 4  point-to-point ICP (fine registration)
segmentation  step 5  per-element fragments, denoising
completion    step 6  top slice, clustering, convex hull, equation 4-1
rules         step 7  monotone, precedence and not-detected rules across dates
planning      step 8  as-planned POC and differences
spr811        steps 3-6 for one scan date, composed as in the report (``Spr811Method``)
coverage      steps 3-6 of the default method (``CoverageMethod``), with visibility, point_to_plane
auto_registration  step 2 without control points (coarse = "auto")
base          the protocol a method follows; ``build_method(config)`` picks it by ``config.method``
neighbours    the KD-tree every step queries (pykdtree, Morton-ordered queries, exact ICP correspondence tracking)
"""

from ..config import METHODS, ProjectConfig
from .base import Method
from .coverage import CoverageMethod
from .spr811 import Spr811Method

_BY_NAME: dict[str, type] = {cls.name: cls for cls in (CoverageMethod, Spr811Method)}
assert set(_BY_NAME) == set(METHODS), "config.METHODS and the method classes disagree"


def build_method(config: ProjectConfig) -> Method:
    """The method ``config.method`` names, configured by ``config``."""
    return _BY_NAME[config.method](config)
