"""Render a headless demo video of one episode: a thin wrapper of ``python -m tinav.demo``.

Usage (the arguments are those of ``python -m tinav.demo``; ``--help`` lists them)::

    python demos/episode_video.py --data DATA --split val_unseen --agent expert --out demo.mp4
    python demos/episode_video.py --data DATA --agent checkpoint --checkpoint runs/demo/last.pt --out demo.mp4
"""

from __future__ import annotations

import sys

from tinav.demo import main

if __name__ == "__main__":
    main(sys.argv[1:])
