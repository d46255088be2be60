"""Loading traverses: folders of images, videos and arrays -> tiny grey frames.

A *traverse* is one recording of a route: an ordered sequence of frames. The loaders
here decode each frame, run it through a :class:`~seqslam_rs.camera.Preprocess`
pipeline (grey -> crop -> resize -> optional exposure normalisation -> uint8) and keep
only the small result, so a traverse of thousands of full-resolution images needs only
``N * Ry * Rx`` bytes.

* :func:`load_folder` - a folder, a glob pattern or an explicit list of image files;
* :func:`load_video` - a video file (OpenCV ``VideoCapture``), optionally through a chain
  of simulated camera effects;
* :func:`load_traverse` - dispatches on the kind of source (array, folder/glob/list,
  video file).

Frame indices are 0-based positions in the returned :class:`Traverse` (after
subsampling); :attr:`Traverse.names` maps them back to the source files or video frame
numbers.
"""

from __future__ import annotations

from .images import IMAGE_EXTENSIONS, MAX_IMAGE_PIXELS, list_images, load_folder, natural_sort_key, read_image
from .loading import iter_frames, load_traverse
from .traverse import Traverse
from .video import VIDEO_EXTENSIONS, load_video

__all__ = [
    "IMAGE_EXTENSIONS",
    "VIDEO_EXTENSIONS",
    "Traverse",
    "natural_sort_key",
    "list_images",
    "read_image",
    "load_folder",
    "load_video",
    "load_traverse",
    "iter_frames",
    "MAX_IMAGE_PIXELS",
]
