"""seqslam_rs: SeqSLAM visual place recognition with a fast Rust core.

>>> from seqslam_rs import match
>>> result = match(reference_frames, query_frames)          # uint8 [N, H, W] each
>>> result.reference_index                                   # int64 [M], -1 = no sequence
"""

from ._core import __version__, simd_levels
from .matching import (
    difference_matrix,
    distance_matrix,
    make_templates,
    match,
    match_descriptors,
    match_matrix,
    match_templates,
    normalise_neighbourhood,
    normalise_queries,
    patch_normalise,
    search,
    trajectories,
)
from .online import Localizer, Map, Match
from .params import PRESETS, Params
from .result import MatchResult

__all__ = [
    "__version__",
    "Localizer",
    "Map",
    "Match",
    "MatchResult",
    "PRESETS",
    "Params",
    "difference_matrix",
    "distance_matrix",
    "make_templates",
    "match",
    "match_descriptors",
    "match_matrix",
    "match_templates",
    "normalise_neighbourhood",
    "normalise_queries",
    "patch_normalise",
    "search",
    "simd_levels",
    "trajectories",
]
