"""hemidiff-record: teleoperate a gym_bimanual task and record demonstrations as LeRobotDataset episodes.

    hemidiff-record --root=DIR [--env_id=gym_bimanual/LiftTray-v0] [--teleop.type=bi_gello ...] [--controls=auto]

Options: `lerobot_hemidiff.workflows.record.RecordConfig` (draccus); keys, leaders and crash safety: that module.
"""

import logging
import sys

import draccus
from draccus.utils import DecodingError, ParsingError

from lerobot_hemidiff.workflows.record import RecordConfig, record


def main(args: list[str] | None = None) -> int:
    """Console entry point `hemidiff-record`."""
    from lerobot.utils.import_utils import register_third_party_plugins

    import lerobot_hemidiff.teleop  # noqa: F401  (registers bi_gello)

    logging.basicConfig(level=logging.INFO)
    register_third_party_plugins()
    try:
        cfg = draccus.parse(RecordConfig, args=args)
    except (DecodingError, ParsingError) as error:
        # draccus reports a failed __post_init__ as "Couldn't instantiate class RecordConfig": show the reason.
        print(f"hemidiff-record: error: {error.__cause__ or error}", file=sys.stderr)
        return 2
    try:
        saved = record(cfg)
    except KeyboardInterrupt:
        print("Interrupted: episodes saved before this one are intact.", file=sys.stderr)
        return 130
    print(f"{saved} episode(s) saved to {cfg.root}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
