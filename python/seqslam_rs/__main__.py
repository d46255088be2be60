"""``python -m seqslam_rs``: the ``seqslam-rs`` command line."""

from .cli import main

raise SystemExit(main())
