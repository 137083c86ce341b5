"""The companion computer's HuMAQ process: link, vehicle, sensors, head, core, controller.

Its events are records of the `companion` logger; nothing shows them until a command sets up
logging (companion.cli.console), so campaigns and replay stay quiet.
"""

import logging

logging.getLogger(__name__).addHandler(logging.NullHandler())
