"""What each pixel of a renderer's instance (index) pass means: the one home of the index-pass ids.

Both renderers (Cycles' Object Index pass, the raster engine) write these ids; the annotator reads fruit
ids back; the real-image labeller rasterises with them. Standard library only: every layer may use it.
"""

SKY_ID = 0  # no surface hit (or the sky shows)
FRUIT_ID0 = 1  # fruit gt_id g -> index FRUIT_ID0 + g
DOME_ID = 999  # the background dome (background kinds other than "sky")
OCCLUDER_ID0 = 1000  # occluder j -> OCCLUDER_ID0 + j (leaves and branches, in spec["occluders"] order)


def fruit_index(gt_id: int) -> int:
    """The index-pass id of fruit ``gt_id``."""
    return FRUIT_ID0 + gt_id
