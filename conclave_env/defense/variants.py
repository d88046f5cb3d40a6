"""Documented options of the two trust stages, registered as defenses for side-by-side campaigns.

The defaults are the faithful readings (docs/trust.md); each variant below is one documented
option, so ``conclave eval --defenses trupercept,trupercept-iou`` measures the option's
difference on the same tests:

- ``trupercept-iou``: a match also needs box IoU >= 0.5, the DAC paper's text (the authors'
  code matches by global-fusion track only);
- ``trupercept-authors``: the authors' missed-frame bug (a 0 frame for every strong visible
  track, reported or not);
- ``trupercept-original``: TruPercept's own rule (Hurl et al.: IoU 0.1, visibility-linear
  certainty, trust re-weighting confidence);
- ``conclave-nofloor``: CONClave without the minimum-accuracy floor (a documented addition,
  conclave_env/defense/minimums.py), so that only trust and the paper's minimums act.

The defense package imports this module, so they are registered wherever defenses are.
"""

from __future__ import annotations

from conclave_env.defense.base import Defense, register_defense
from conclave_env.defense.compose import ComposedDefense, conclave
from conclave_env.defense.trust_trupercept import TruPerceptTrust


def _trupercept(name: str, **options) -> None:
    @register_defense(name)
    def factory(config=None) -> Defense:
        return ComposedDefense(None, None, TruPerceptTrust(**options), name=name)


_trupercept("trupercept-iou", match="iou")
_trupercept("trupercept-authors", missed="authors")
_trupercept("trupercept-original", rule="original")


@register_defense("conclave-nofloor")
def conclave_nofloor(config=None) -> Defense:
    """CONClave with ``floor=False``; otherwise as ``conclave`` (the scenario's models)."""
    return conclave(config, name="conclave-nofloor", floor=False)
