"""Classes of robot body pairs, and collision filters that remove whole classes from the model.

One classification for the contact census (:mod:`warpfall.study.evaluation.census`), which counts
contacts per class, and for :attr:`EnvConfig.exclude_pairs`, which filters classes out of
collision: so a class the census finds useless is the class the option removes. Plain names (no
Warp) apart from :func:`exclude_pair_classes`, which edits a Newton builder before its model is
finalized, where Newton turns shape filter pairs into MuJoCo ``<exclude>`` body pairs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import newton

SELF_CLASSES = ("within a hand", "adjacent links", "left-right", "same arm", "arm-trunk", "trunk")
"""Self-collision pair classes, the first that fits: a hand and its fingers, or two fingers of one
hand; parent and child bodies (joined by one joint); a left against a right body; two other bodies
of one arm; an arm against the trunk (base, ball, wheels, torso, neck, head); two trunk bodies."""
EXCLUDE_NAMES = {
    "within_hand": "within a hand",
    "adjacent": "adjacent links",
    "left_right": "left-right",
    "same_arm": "same arm",
    "arm_trunk": "arm-trunk",
    "trunk": "trunk",
}
"""``EnvConfig.exclude_pairs`` names -> the census class each removes from collision."""


def pair_class(a: str, b: str, adjacent: bool) -> str:
    """The :data:`SELF_CLASSES` entry of robot links ``a`` and ``b`` (short names, e.g. ``l_hand``);
    ``adjacent``: one is the other's parent."""
    side = {n: n[:2] if n[:2] in ("l_", "r_") else "" for n in (a, b)}
    hand = all(side[n] and n[2:].startswith(("hand", "finger")) for n in (a, b))
    if hand and side[a] == side[b]:
        return "within a hand"
    if adjacent:
        return "adjacent links"
    if side[a] and side[b]:
        return "left-right" if side[a] != side[b] else "same arm"
    return "arm-trunk" if side[a] or side[b] else "trunk"


def check_exclude_names(names) -> tuple[str, ...]:
    """``names`` as a tuple of :data:`EXCLUDE_NAMES` keys (a ValueError names a bad one)."""
    if isinstance(names, str):
        names = (names,)
    names = tuple(names)
    bad = [n for n in names if n not in EXCLUDE_NAMES]
    if bad or len(set(names)) != len(names):
        raise ValueError(
            f"exclude_pairs={names!r}: {'unknown ' + repr(bad) if bad else 'a repeated name'}; "
            f"accepted: {', '.join(EXCLUDE_NAMES)} (pair classes of the census)"
        )
    return names


def body_pairs(names: list[str], parent: dict[int, int], classes: tuple[str, ...]) -> list[tuple[int, int]]:
    """Body index pairs ``(i, j)``, ``i < j``, of links ``names`` whose :func:`pair_class` is in the
    census ``classes``; ``parent`` maps a child body to its parent body."""
    out = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            adjacent = parent.get(i) == j or parent.get(j) == i
            if pair_class(names[i], names[j], adjacent) in classes:
                out.append((i, j))
    return out


def exclude_pair_classes(b: newton.ModelBuilder, exclude: tuple[str, ...]) -> int:
    """Filter every shape pair of ``b``'s body pairs in the :data:`EXCLUDE_NAMES` classes
    ``exclude`` out of collision (before :meth:`replicate`, so every world gets them); returns the
    number of body pairs filtered. Newton's MuJoCo solver writes a body pair whose shape pairs are
    all filtered as a MuJoCo contact exclusion, so MuJoCo Warp never tests it."""
    from warpfall.sim.usd_import import short_names

    classes = tuple(EXCLUDE_NAMES[n] for n in check_exclude_names(exclude))
    if not classes:
        return 0
    names = short_names(b.body_label)
    parent = {c: p for p, c in zip(b.joint_parent, b.joint_child, strict=True) if p >= 0}
    shapes: dict[int, list[int]] = {}
    for s, body in enumerate(b.shape_body):
        shapes.setdefault(int(body), []).append(s)
    have = set(b.shape_collision_filter_pairs)
    pairs = body_pairs(names, parent, classes)
    for i, j in pairs:
        for sa in shapes.get(i, ()):
            for sb in shapes.get(j, ()):
                if (min(sa, sb), max(sa, sb)) not in have:
                    b.add_shape_collision_filter_pair(sa, sb)
    return len(pairs)
