#!/bin/sh
# Starts ArduCopter SITL as sim_vehicle.py would (without MAVProxy), from a fresh working directory: no eeprom.bin,
# so the parameters are copter.parm's (plus ARDUPILOT_PARAMS) at every start. MAVLink: SERIAL0 on TCP 5760.
#
# Environment (defaults after ":-"):
#   SITL_SPEEDUP        simulation speed-up (:-1).
#   ARDUPILOT_PARAMS    extra parameters, NAME=VALUE separated by spaces or commas, e.g.
#                       "GUID_OPTIONS=8 SIM_WIND_SPD=0"; written to a defaults file loaded after copter.parm.
#   ARDUPILOT_MODEL     the SITL physics model (:-quad).
#   ARDUPILOT_HOME      lat,lon,alt,heading (:-the CMAC field sim_vehicle.py uses).
#   ARDUPILOT_BIN, ARDUPILOT_DEFAULTS  the binary and the base defaults file (set by the image).
# Arguments are passed on to arducopter.
set -eu

: "${ARDUPILOT_BIN:=/opt/ardupilot/bin/arducopter}"
: "${ARDUPILOT_DEFAULTS:=/opt/ardupilot/copter.parm}"
: "${ARDUPILOT_MODEL:=quad}" "${SITL_SPEEDUP:=1}"
: "${ARDUPILOT_HOME:=-35.363261,149.165230,584,353}"

log() { echo "ardupilot-sitl: $*" >&2; }

case $SITL_SPEEDUP in
    '' | *[!0-9.]* | *.*.* | .) ok=no ;;
    *) if awk -v v="$SITL_SPEEDUP" 'BEGIN { exit !(v + 0 > 0) }'; then ok=yes; else ok=no; fi ;;
esac
if [ "$ok" != yes ]; then
    log "SITL_SPEEDUP must be a positive number, not '$SITL_SPEEDUP'"
    exit 2
fi

# Validate ARDUPILOT_PARAMS before anything is created.
params=
set -f  # no globbing of the words below
for kv in $(printf '%s' "${ARDUPILOT_PARAMS:-}" | tr ',' ' '); do
    name=${kv%%=*}
    value=${kv#*=}
    case $kv in *=*) ;; *) name= ;; esac
    case $name in '' | *[!A-Z0-9_]*) log "ARDUPILOT_PARAMS: '$kv' is not NAME=VALUE (NAME in A-Z0-9_)"; exit 2 ;; esac
    case $value in '' | *[!0-9eE.+-]*) log "ARDUPILOT_PARAMS: '$kv' has no numeric value"; exit 2 ;; esac
    params="$params$name $value
"
done
set +f

run=$(mktemp -d "${TMPDIR:-/tmp}/arducopter.XXXXXX")
defaults=$ARDUPILOT_DEFAULTS
if [ -n "$params" ]; then
    printf '%s' "$params" >"$run/extra.parm"
    defaults="$defaults,$run/extra.parm"
    log "extra parameters: $(printf '%s' "$params" | tr '\n' ' ')"
fi

cd "$run"
log "model $ARDUPILOT_MODEL, speed-up $SITL_SPEEDUP, defaults $defaults, working directory $run"
exec "$ARDUPILOT_BIN" --model "$ARDUPILOT_MODEL" --speedup "$SITL_SPEEDUP" --slave 0 \
    --defaults "$defaults" --sim-address=127.0.0.1 -I0 --home "$ARDUPILOT_HOME" "$@"
