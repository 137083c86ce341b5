"""The files that go on the flight controller: the Lua light script runs under Lua 5.3 (the
version ArduPilot embeds) against stand-ins for the scripting bindings it calls, and the .parm
file configures what the companion's preflight checks require."""

from __future__ import annotations

from pathlib import Path

import pytest

lua53 = pytest.importorskip("lupa.lua53")

ARDUPILOT_DIR = Path(__file__).resolve().parents[2] / "companion" / "ardupilot"

# Minimal ArduPilot scripting bindings, in Lua, recording what the script does.
BINDINGS = """
sent = {}
texts = {}
params = {}
pin_voltage = {}
gcs = {
  send_named_float = function(self, name, value) sent[#sent + 1] = {name, value} end,
  send_text = function(self, severity, text) texts[#texts + 1] = text end,
}
param = {
  add_table = function(self, key, prefix, n) table_prefix = prefix; return true end,
  add_param = function(self, key, index, name, default)
    params[table_prefix .. name] = default; return true end,
}
function Parameter()
  local p = {}
  function p:init(name) if params[name] == nil then return false end; p.name = name; return true end
  function p:get() return params[p.name] end
  return p
end
hal = {
  analog_pin = function()
    local a = {pin = -1}
    function a:set_pin(pin) a.pin = pin; return true end
    function a:voltage_average() return pin_voltage[a.pin] or 0 end
    return a
  end,
}
"""


def _load_script(lua):
    lua.execute(BINDINGS)
    source = (ARDUPILOT_DIR / "light_sensor.lua").read_text()
    # ArduPilot runs the chunk, which returns the first (function, delay_ms) schedule
    return lua.execute(source)


def test_light_script_sends_scaled_counts_at_its_rate():
    lua = lua53.LuaRuntime(unpack_returned_tuples=True)
    lua.execute("pin_voltage = {}")
    g = lua.globals()
    fn, delay_ms = _load_script(lua)
    assert delay_ms == 1000 // 20  # LGT_RATE_HZ default 20
    g.pin_voltage[15] = 1.65  # half of LGT_VREF 3.3 V on the default pin
    fn, delay_ms = fn()
    sent = g.sent
    name, value = sent[len(sent)][1], sent[len(sent)][2]
    assert name == "LIGHT"
    assert value == pytest.approx(1023 / 2, abs=0.5)
    assert len(name) <= 10  # NAMED_VALUE_FLOAT name field


def test_light_script_clamps_and_inverts():
    lua = lua53.LuaRuntime(unpack_returned_tuples=True)
    fn, _ = _load_script(lua)
    g = lua.globals()
    g.params["LGT_INVERT"] = 1
    g.pin_voltage[15] = 5.0  # above VREF: clamps to full scale, inverted -> 0
    fn()
    assert g.sent[len(g.sent)][2] == 0


def test_light_script_silent_when_disabled():
    lua = lua53.LuaRuntime(unpack_returned_tuples=True)
    fn, _ = _load_script(lua)
    g = lua.globals()
    before = len(g.sent)
    g.params["LGT_ENABLE"] = 0
    _, delay_ms = fn()
    assert len(g.sent) == before
    assert delay_ms == 1000


def _parm() -> dict[str, float]:
    values = {}
    for line in (ARDUPILOT_DIR / "humaq-rover.parm").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, value = line.split()
            values[name] = float(value)
    return values


def test_parm_file_sets_what_the_companion_checks():
    values = _parm()
    assert values["SERVO9_FUNCTION"] == 0  # DO_SET_SERVO only works on function 0/1/51-66
    assert values["RNGFND1_ORIENT"] == 0
    assert values["RNGFND1_MAX"] == pytest.approx(2.55)
    assert values["RNGFND1_MAX_CM"] == 255
    assert values["SCR_ENABLE"] == 1
    assert values["FS_ACTION"] == 2  # Hold
    assert values["SERIAL2_PROTOCOL"] == 2  # MAVLink2
    assert all(len(name) <= 16 for name in values)  # MAVLink param_id is 16 chars


SITL_LAMP_BINDINGS = """
rover = {north = 0, east = 0, yaw = 0}
servo_pwm = {}
function _vec(x, y) return {x = function(self) return x end, y = function(self) return y end} end
function _loc(n, e)
  return {n = n, e = e, get_distance_NE = function(self, other)
    return _vec(other.n - self.n, other.e - self.e) end}
end
ahrs = {
  get_location = function(self) return _loc(rover.north, rover.east) end,
  get_home = function(self) return _loc(0, 0) end,
  get_yaw = function(self) return rover.yaw end,
}
SRV_Channels = {get_output_pwm_chan = function(self, chan) return servo_pwm[chan] end}
"""


def _sitl_lamp(lua):
    lua.execute(BINDINGS)
    lua.execute(SITL_LAMP_BINDINGS)
    return lua.execute((ARDUPILOT_DIR / "sitl_light.lua").read_text())


def test_sitl_lamp_reads_bright_toward_the_lamp_and_ambient_away():
    lua = lua53.LuaRuntime(unpack_returned_tuples=True)
    fn, delay_ms = _sitl_lamp(lua)
    g = lua.globals()
    assert delay_ms == 1000 // 20
    # rover 2 m south of the lamp (lamp at N4 E2 by default), facing north, head at the bow
    g.rover.north, g.rover.east, g.rover.yaw = 2.0, 2.0, 0.0
    g.servo_pwm[8] = 1000
    fn()
    toward = g.sent[len(g.sent)][2]
    assert toward == pytest.approx(40 + 600 / 4)
    # head turned to sector 4 (180 deg, PWM 1500): the lamp is behind the sensor
    g.servo_pwm[8] = 1500
    fn()
    assert g.sent[len(g.sent)][2] == pytest.approx(40)
    # head at sector 2 (90 deg) with the rover facing west (yaw -90 deg): sensor points north again
    g.servo_pwm[8] = 1250
    g.rover.yaw = -3.141592653589793 / 2
    fn()
    assert g.sent[len(g.sent)][2] == pytest.approx(toward)
