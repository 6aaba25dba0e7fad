"""The words of a verdict, which every chapter's beside-the-paper tables mark and the report
counts (:mod:`lander.book.report.verdicts` grades with them)."""

from __future__ import annotations

#: Outcomes that agree with the paper / disagree with it (before the scale suffix).
AGREE: tuple[str, ...] = ("consistent", "matches", "supports")
DIFFER: tuple[str, ...] = ("differs", "does not support")
#: Appended to every graded verdict below paper scale.
REDUCED_SUFFIX = " (reduced scale)"
