"""lerobot-eval against crobo's own rollout, episode by episode: one row of docs/lerobot.md's
table per call (resumable), or the table of every finished row. Run with .venv-lerobot's Python:

    .venv-lerobot/bin/python scripts/lerobot_agreement.py row --cache agreement \
        --task reacher/easy --encoder random:tiny-6/8@64 --demos 5 --steps 100 --episodes 5
    .venv-lerobot/bin/python scripts/lerobot_agreement.py table --cache agreement

The stages and their folders: crobo.evaluation.lerobot.agreement; the options: --help.
"""

import sys

from crobo.evaluation.lerobot.command import main

if __name__ == "__main__":
    sys.exit(main())
