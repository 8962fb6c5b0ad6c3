"""The organs of the explore experiment, each with its area and the truth for scoring."""

from __future__ import annotations

from dataclasses import dataclass

from palpate.plants.tissue import Tissue

from .rules import MM


EXPLORE_PHANTOMS = ("two-material", "kidney-inclusion")
"""The organs :func:`explore_phantom` builds: the two-material silicone phantom (Fig. 11) and the kidney
lobe with a stiff disc inclusion. (Not the cleft phantoms: their slots have no floor and take the top
surface away within a probe's reach, so a force-controlled scan falls in; see the package docstring.)"""

INCLUSION_RATIO = 3.0
"""Stiffness of the kidney lobe's inclusion over the organ's (a stiff nodule)."""


@dataclass(frozen=True, eq=False)
class ExplorePhantom:
    """An organ for :func:`explore`: the Tissue, the operator's area (m) and the truth for scoring."""

    name: str
    tissue: Tissue
    area: tuple
    truth: object
    normal: tuple = (0.0, 0.0, 1.0)


def explore_phantom(name: str = "two-material") -> ExplorePhantom:
    """One of ``EXPLORE_PHANTOMS`` as a Tissue with its area and truth.

    * "two-material": ``stiffness_phantom()`` (friction 0.3), its 16 x 16 mm area.
    * "kidney-inclusion": the kidney lobe's surface (``kidney_lobe()``), 40 N/m, with a
      disc of radius 5 mm at (-2, 3) mm, ``INCLUSION_RATIO`` times stiffer; friction 0.3 (a
      palpation's preload slides the contact when its approach errs from the true normal
      by more than atan(mu): 17 deg at 0.3, 6 deg at 0.1);
      the lobe's 20 x 20 mm patch, scanned with its a-priori normal.
    """
    from palpate.plants.fields import Disc, StiffnessMap
    from palpate.plants.phantoms import KIDNEY_STIFFNESS, kidney_lobe, stiffness_phantom

    if name == "two-material":
        ph = stiffness_phantom()
        return ExplorePhantom(name, Tissue(ph.surface, ph.stiffness, friction=ph.friction), ph.bounds, ph)
    if name == "kidney-inclusion":
        lobe = kidney_lobe()
        x, y = lobe.surface.x, lobe.surface.y
        k = StiffnessMap.from_regions(x, y, KIDNEY_STIFFNESS,
                                      [Disc((-2.0 * MM, 3.0 * MM), 5.0 * MM, INCLUSION_RATIO * KIDNEY_STIFFNESS)])
        tissue = Tissue(lobe.surface, k, friction=0.3)
        return ExplorePhantom(name, tissue, lobe.bounds, _LobeTruth(lobe, tissue),
                              tuple(float(v) for v in lobe.a_priori_normal))
    raise ValueError(f"phantom must be one of {EXPLORE_PHANTOMS}, got {name!r}")


class _LobeTruth:
    """The lobe's exact height with the inclusion tissue's stiffness (for :func:`score_exploration`)."""

    def __init__(self, lobe, tissue):
        self.lobe, self.tissue = lobe, tissue
        self.surface, self.stiffness, self.clefts = tissue.surface, tissue.stiffness, ()

    def true_height(self, x, y):
        return self.lobe.true_height(x, y)

    def contact_stiffness(self, x, y):
        return self.tissue.contact_stiffness(x, y)


