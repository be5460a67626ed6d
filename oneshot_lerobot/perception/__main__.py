"""`python -m oneshot_lerobot.perception twin-objects OUT.yaml`: write the default twin's object database."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2 or args[0] != "twin-objects":
        print("usage: python -m oneshot_lerobot.perception twin-objects OUT.yaml", file=sys.stderr)
        return 2
    from .objects import TWIN_HEADER, save_objects, twin_object_database

    out = save_objects(twin_object_database(), args[1], TWIN_HEADER)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
