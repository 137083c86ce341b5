"""An ArduPilot-Rover-SITL-style simulator for HuMAQ, served over MAVLink.

`sitl.virtual.VirtualSitl` runs it in-process on a virtual clock (campaigns);
`humaq sitl` / `python -m sitl` serves it over TCP in real time × speedup. The package never
imports `companion`: the two meet only through MAVLink bytes.
"""
