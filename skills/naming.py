"""Readable skill names from what the skills do to the world.

The toolkit does not know what the world is: the caller passes `namer`, a function from one
segment's observations to the name of what that segment achieved (or None). Each skill takes
the name most of its segments get; a name two skills would share gets a number.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence

import numpy as np

from skills.segments import Segments

SegmentNamer = Callable[[np.ndarray], str | None]


def name_skills(
    observations: Sequence[np.ndarray], segments: Segments, namer: SegmentNamer | None = None
) -> list[str]:
    """One name per skill id; `skill k` where no namer is given or no segment is named."""
    votes: list[Counter] = [Counter() for _ in range(segments.n_skills)]
    if namer is not None:
        for seg in segments.walk([len(obs) - 1 for obs in observations]):
            name = namer(observations[seg.trajectory][seg.start : seg.end + 1])
            if name is not None:
                votes[seg.skill][name] += 1
    names = [v.most_common(1)[0][0] if v else f"skill {k}" for k, v in enumerate(votes)]
    seen: Counter = Counter()
    unique = []
    for name in names:
        seen[name] += 1
        unique.append(name if seen[name] == 1 else f"{name} ({seen[name]})")
    return unique
