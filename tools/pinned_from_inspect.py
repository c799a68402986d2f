"""Print ``name==version`` for every distribution pip installed, from ``pip inspect``.

The ROS wheels also drop egg-info folders for their own Python packages (rclpy,
std_msgs, ...); those are no distributions on the index, and ``pip freeze``
would pin them.  The local CPU torch reports ``2.13.0+cpu``: pin the public version.
"""

import json
import sys


def main() -> int:
    """Filter ``pip inspect`` JSON on stdin to installable pins on stdout."""
    pins = []
    for dist in json.load(sys.stdin)["installed"]:
        if dist.get("installer") == "pip":
            meta = dist["metadata"]
            version = meta["version"].split("+")[0]
            pins.append(f"{meta['name']}=={version}")
    print("\n".join(sorted(pins, key=str.lower)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
