"""What may name a terrain class: the rule every place a label enters applies (a segments
CSV, an import's class folder or ``--label``, a feature table at train/evaluate)."""

from __future__ import annotations

__all__ = ["UNKNOWN_LABEL", "label_problem"]

# The answer live, replay and evaluate give a window they do not classify.
UNKNOWN_LABEL = "unknown"


def label_problem(label: str) -> str | None:
    """Why ``label`` cannot name a terrain class (the end of a one-line error), or None.

    Refused: a blank label (it prints as nothing; an empty one marks an unlabelled window),
    one with spaces at its ends (it prints as another class's name),
    one holding a control character (a newline, NUL: it breaks the line it is printed on)
    and :data:`UNKNOWN_LABEL` in any case (the JSON lines, the Foxglove panel and the
    report could not tell that class from the answer for a window not classified).
    """
    from tracksense.inputs import control_character

    if not label.strip():
        return "is blank: a class needs a name (an empty label marks an unlabelled window)"
    if label != label.strip():
        return (
            f"has spaces at its ends: {label!r} and {label.strip()!r} would be two classes; "
            "strip them"
        )
    if (ch := control_character(label)) is not None:
        return f"holds the control character {ch}: a class name is printed on one line"
    if label.strip().casefold() == UNKNOWN_LABEL:
        return (
            f"is the answer {UNKNOWN_LABEL!r} live, replay and evaluate give a window they do "
            "not classify (out of distribution, stale, invalid): name the class otherwise"
        )
    return None
