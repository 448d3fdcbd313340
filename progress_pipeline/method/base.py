"""The protocol every method of steps 3-6 follows, so the stages compose any of them alike.

A method is built from the project's configuration (``build_method``) and then measures one scan date at a
time: register the scan to the design, segment it per element, measure each element's POC. Steps 1-2 (the
virtual cloud, the coarse transform) and 7-8 (the rules across dates, the plan) are the same for every method.
"""

from __future__ import annotations

from typing import ClassVar, Protocol

import numpy as np

from ..model import ElementResult, Segments, VirtualCloud
from .coarse import CoarseRegistration
from .registration import Registration

Meshes = list[tuple[np.ndarray, np.ndarray]]  # (vertices, faces) per element, design frame


class Method(Protocol):
    name: ClassVar[str]

    def register(self, virtual: VirtualCloud, scan: np.ndarray, coarse: CoarseRegistration, where: str) -> Registration:
        """Steps 3-4: the date's composite design -> scan transform (RegistrationError when untrustworthy)."""
        ...

    def segment(self, virtual: VirtualCloud, registration: Registration, scan: np.ndarray) -> Segments:
        """Step 5: per-element fragments of the date (scan frame)."""
        ...

    def measure(
        self, virtual: VirtualCloud, registration: Registration, segments: Segments, scan: np.ndarray, meshes: Meshes
    ) -> list[ElementResult]:
        """Step 6: the date's own POC per element, in the virtual cloud's element order."""
        ...
