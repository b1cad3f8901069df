"""Test helper run as a subprocess: calls std_srvs/Trigger services named on stdin.

Each input line is a service name; each output line is JSON ``{"success", "message"}`` (or
``{"error"}``). rospy lives in this process only, so the test process stays free of rospy's
threads and of the warnings they raise under ``filterwarnings = error``.
"""

from __future__ import annotations

import json
import sys


def main() -> int:
    import rospy
    from std_srvs.srv import Trigger

    proxies: dict[str, object] = {}
    for line in sys.stdin:
        name = line.strip()
        if not name:
            continue
        try:
            if name not in proxies:
                rospy.wait_for_service(name, timeout=30.0)
                proxies[name] = rospy.ServiceProxy(name, Trigger)
            resp = proxies[name]()  # type: ignore[operator]
            out = {"success": bool(resp.success), "message": str(resp.message)}
        except Exception as exc:  # report every failure to the test
            out = {"error": f"{type(exc).__name__}: {exc}"}
        print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
