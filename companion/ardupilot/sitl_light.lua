--[[
  humaq SITL lamp: for runs against REAL ArduPilot Rover SITL, which has no light sensor. It models
  one point lamp near home and sends what the head's light sensor would read as NAMED_VALUE_FLOAT
  "LIGHT" (10-bit counts), exactly as light_sensor.lua does on a real rover, so the companion runs
  unchanged. The head's angle comes from the head servo's commanded PWM (the same map the
  companion's [head] pwm_us uses), the rover's pose from the EKF.

  reading = ambient + intensity / d^2, times a window factor that falls linearly from 1 on the
  sensor axis to 0 at LGS_WIN_DEG off axis; clamped to 0..1023. No shadows: real SITL knows no
  obstacles (its rangefinder reports nothing in range), so only light seeking is exercised.

  Install in SITL: copy to the SITL's scripts/ directory, SCR_ENABLE=1, reboot, set LGS_*, reboot.
]]

local PARAM_TABLE_KEY = 88
local PARAM_PREFIX = "LGS_"
assert(param:add_table(PARAM_TABLE_KEY, PARAM_PREFIX, 9), "humaq sitl lamp: could not add param table")

local function add_param(index, name, default)
  assert(param:add_param(PARAM_TABLE_KEY, index, name, default),
         string.format("humaq sitl lamp: could not add %s%s", PARAM_PREFIX, name))
  local p = Parameter()
  assert(p:init(PARAM_PREFIX .. name), string.format("humaq sitl lamp: no %s%s", PARAM_PREFIX, name))
  return p
end

local LGS_NORTH_M = add_param(1, "NORTH_M", 4.0)   -- lamp position north of home (m)
local LGS_EAST_M = add_param(2, "EAST_M", 2.0)     -- lamp position east of home (m)
local LGS_INTENS = add_param(3, "INTENS", 600)     -- counts at 1 m on the sensor axis
local LGS_AMBIENT = add_param(4, "AMBIENT", 40)    -- counts with the lamp out of view
local LGS_WIN_DEG = add_param(5, "WIN_DEG", 45)    -- half width of the sensor's angular window
local LGS_SERVO = add_param(6, "SERVO", 9)         -- head servo output number (1-based)
local LGS_PWM0 = add_param(7, "PWM0", 1000)        -- PWM with the head facing the bow
local LGS_US_DEG = add_param(8, "US_DEG", 125 / 45) -- PWM microseconds per degree clockwise
local LGS_RATE_HZ = add_param(9, "RATE_HZ", 20)

local FULL_SCALE_COUNTS = 1023
local MIN_DISTANCE_M = 0.1   -- keeps 1/d^2 finite when the rover sits on the lamp

local function wrap180(deg)
  return (deg + 180) % 360 - 180
end

local function reading()
  local here = ahrs:get_location()
  local home = ahrs:get_home()
  if not here or not home then
    return nil
  end
  local ne = home:get_distance_NE(here)          -- rover position from home (north, east)
  local dn = LGS_NORTH_M:get() - ne:x()
  local de = LGS_EAST_M:get() - ne:y()
  local d = math.max(MIN_DISTANCE_M, math.sqrt(dn * dn + de * de))
  local bearing = math.deg(math.atan(de, dn))
  local pwm = SRV_Channels:get_output_pwm_chan(math.floor(LGS_SERVO:get()) - 1) or LGS_PWM0:get()
  local head_deg = (pwm - LGS_PWM0:get()) / LGS_US_DEG:get()
  local axis = math.deg(ahrs:get_yaw()) + head_deg
  local off = math.abs(wrap180(bearing - axis))
  local window = math.max(0, 1 - off / LGS_WIN_DEG:get())
  local value = LGS_AMBIENT:get() + window * LGS_INTENS:get() / (d * d)
  return math.max(0, math.min(FULL_SCALE_COUNTS, value))
end

local function update()
  local value = reading()
  if value then
    gcs:send_named_float("LIGHT", value)
  end
  return update, math.floor(1000 / math.max(1, LGS_RATE_HZ:get()))
end

gcs:send_text(6, "humaq sitl lamp: sending LIGHT")
return update()
