--[[
  humaq light sensor: reads the head's light sensor on an analog pin of the flight controller and
  sends it to every MAVLink link as NAMED_VALUE_FLOAT "LIGHT" (10-bit counts, 0..1023).

  Why a script: ArduPilot has no light-sensor driver. The HuMAQ companion reads this message
  (name configurable on the companion side, light.name) and never requests it: its rate is this
  script's (SET_MESSAGE_INTERVAL for NAMED_VALUE_FLOAT is refused by the autopilot).

  Install: copy to APM/scripts/ on the SD card, set SCR_ENABLE=1, reboot, then set the LGT_*
  parameters below (created by this script on its first run) and reboot again.
  Note: ArduPilot only sends NAMED_VALUE_FLOAT to links that have sent it something, which the
  companion's 1 Hz heartbeat does.
]]

local PARAM_TABLE_KEY = 87        -- must be unique among the scripts on this flight controller
local PARAM_PREFIX = "LGT_"

assert(param:add_table(PARAM_TABLE_KEY, PARAM_PREFIX, 5), "humaq light: could not add param table")

local function add_param(index, name, default)
  assert(param:add_param(PARAM_TABLE_KEY, index, name, default),
         string.format("humaq light: could not add %s%s", PARAM_PREFIX, name))
  local p = Parameter()
  assert(p:init(PARAM_PREFIX .. name), string.format("humaq light: no %s%s", PARAM_PREFIX, name))
  return p
end

-- LGT_ENABLE: 1 sends readings, 0 stays silent
local LGT_ENABLE = add_param(1, "ENABLE", 1)
-- LGT_PIN: analog input pin of the sensor (board specific; see the board's hwdef / wiki page)
local LGT_PIN = add_param(2, "PIN", 15)
-- LGT_RATE_HZ: how often to send (the companion's sweep expects about 20 Hz)
local LGT_RATE_HZ = add_param(3, "RATE_HZ", 20)
-- LGT_VREF: the voltage that maps to full scale (1023 counts), e.g. 3.3 V for a 3.3 V ADC
local LGT_VREF = add_param(4, "VREF", 3.3)
-- LGT_INVERT: 1 when the sensor's voltage falls with light (an LDR on the low side of a divider)
local LGT_INVERT = add_param(5, "INVERT", 0)

local FULL_SCALE_COUNTS = 1023    -- the paper's 10-bit light reading
local MAV_SEVERITY_WARNING = 4

local analog = hal.analog_pin()
if not analog then
  gcs:send_text(MAV_SEVERITY_WARNING, "humaq light: no free analog channel")
  return
end

local function period_ms()
  local hz = LGT_RATE_HZ:get()
  if hz < 1 then hz = 1 end
  return math.floor(1000 / hz)
end

local function update()
  if LGT_ENABLE:get() < 1 then
    return update, 1000
  end
  analog:set_pin(math.floor(LGT_PIN:get()))
  local vref = LGT_VREF:get()
  if vref <= 0 then vref = 3.3 end
  local fraction = analog:voltage_average() / vref
  if LGT_INVERT:get() >= 1 then fraction = 1 - fraction end
  fraction = math.max(0, math.min(1, fraction))
  gcs:send_named_float("LIGHT", fraction * FULL_SCALE_COUNTS)
  return update, period_ms()
end

gcs:send_text(6, "humaq light: sending LIGHT")
return update()
