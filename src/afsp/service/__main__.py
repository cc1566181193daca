"""``python -m afsp.service``: serve with the configuration in ``$AFSP_SERVICE_CONFIG`` (JSON of
:class:`~afsp.service.config.ServiceConfig`'s fields other than the token, which comes from
``$AFSP_SERVICE_TOKEN``). This is how :class:`~afsp.service.server.ServiceProcess` starts a child service
without going through the command line; people use ``afsp serve``."""

import json
import logging
import os
import sys

from afsp.service.config import ServiceConfig, read_token
from afsp.service.server import serve

CONFIG_ENV = "AFSP_SERVICE_CONFIG"


def main() -> int:
    # The same stderr logging as ``afsp serve``: uvicorn's records (the access log) go through it.
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    fields = json.loads(os.environ.get(CONFIG_ENV, "{}"))
    if "memory" in fields and fields["memory"] is not None:
        from pathlib import Path

        fields["memory"] = Path(fields["memory"])
    try:
        serve(ServiceConfig(**fields, token=read_token()))
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
