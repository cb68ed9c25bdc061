"""The names of evaluate()'s rows, for the evaluation that writes them and the tables that
read them back (which should not import the evaluation's plots and plans to spell them)."""

SCAN_CONTEXT = "Scan Context"
TINY_IMAGES = "tiny images"
# A network's branches alone: "LCPR image branch", ...
BRANCH_LABELS = {"image": "image branch", "points": "point branch", "fusion": "fusion branch"}
UNTRAINED = "untrained"  # "LCPR (untrained)"
# Suffixes of the rows re-ranked by registration, or matched as sequences of frames.
VERIFICATION = " + verification"
SEQUENCE = " + sequence"
