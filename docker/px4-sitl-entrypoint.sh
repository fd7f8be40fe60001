#!/bin/sh
# Starts PX4 SITL with SIH (headless) from a fresh rootfs, i.e. PX4's default parameters at every start.
#
# Environment (defaults after ":-"):
#   PX4_OFFBOARD_HOST   host (name or IPv4) of the offboard API, which PX4 sends to on UDP 14540; empty: PX4's
#                       default, 127.0.0.1 until a packet arrives from elsewhere. In compose: the service.
#   PX4_GCS_HOST        host of a ground station (UDP 14550), optional; an unresolvable one is only a warning.
#   PX4_RESOLVE_TIMEOUT seconds to wait for PX4_OFFBOARD_HOST to resolve (:-60): in compose the other container
#                       may not exist yet.
#   PX4_SIM_SPEED_FACTOR  simulation speed factor (:-1), read by SIH and by rcS. 1 (or empty) is passed on as unset:
#                       whenever the variable is set, v1.15.4's rcS overwrites COM_DL_LOSS_T, COM_RC_LOSS_T,
#                       COM_OF_LOSS_T and COM_OBC_LOSS_T with factor x (10, 0.5, 0.5, 5), which at 1 halves the
#                       offboard-loss timeout COM_OF_LOSS_T (default 1.0 s); unset, every parameter is PX4's default.
#   PX4_SIM_MODEL, PX4_SYS_AUTOSTART, PX4_SIMULATOR  (:-sihsim_quadx, 10040, sihsim): the airframe.
#   PX4_HOME_LAT, PX4_HOME_LON  optional, read by px4-rc.simulator (SIH_LOC_LAT0/LON0).
#   PX4_DIR             the build directory holding bin/ and etc/ (:-/opt/px4_sitl_default).
# Arguments (px4 options, e.g. -i 1) are passed on to px4, before its data directory.
set -eu

: "${PX4_DIR:=/opt/px4_sitl_default}"
: "${PX4_SIM_MODEL:=sihsim_quadx}" "${PX4_SYS_AUTOSTART:=10040}" "${PX4_SIMULATOR:=sihsim}"
: "${PX4_SIM_SPEED_FACTOR:=1}" "${PX4_RESOLVE_TIMEOUT:=60}"
export PX4_SIM_MODEL PX4_SYS_AUTOSTART PX4_SIMULATOR

log() { echo "px4-sitl: $*" >&2; }

# The first IPv4 address of $1 (mavlink's -t takes an address), retried for $2 seconds; empty if none.
resolve4() {
    waited=0
    while :; do
        ip=$(getent ahostsv4 "$1" 2>/dev/null | awk 'NR == 1 { print $1 }') || ip=
        if [ -n "$ip" ] || [ "$waited" -ge "$2" ]; then
            printf '%s' "$ip"
            return 0
        fi
        sleep 1
        waited=$((waited + 1))
    done
}

case $PX4_SIM_SPEED_FACTOR in
    '' | *[!0-9.]* | *.*.* | .) ok=no ;;
    *) if awk -v v="$PX4_SIM_SPEED_FACTOR" 'BEGIN { exit !(v + 0 > 0) }'; then ok=yes; else ok=no; fi ;;
esac
if [ "$ok" != yes ]; then
    log "PX4_SIM_SPEED_FACTOR must be a positive number, not '$PX4_SIM_SPEED_FACTOR'"
    exit 2
fi
if awk -v v="$PX4_SIM_SPEED_FACTOR" 'BEGIN { exit !(v + 0 == 1) }'; then
    unset PX4_SIM_SPEED_FACTOR  # real time: SIH's default, and rcS leaves the failsafe timeouts alone
else
    export PX4_SIM_SPEED_FACTOR
fi
PX4_DIR=$(cd "$PX4_DIR" && pwd)

unset PX4_OFFBOARD_IP PX4_GCS_IP
if [ -n "${PX4_OFFBOARD_HOST:-}" ]; then
    PX4_OFFBOARD_IP=$(resolve4 "$PX4_OFFBOARD_HOST" "$PX4_RESOLVE_TIMEOUT")
    if [ -z "$PX4_OFFBOARD_IP" ]; then
        log "cannot resolve PX4_OFFBOARD_HOST=$PX4_OFFBOARD_HOST (waited ${PX4_RESOLVE_TIMEOUT} s)"
        exit 1
    fi
    export PX4_OFFBOARD_IP
    log "offboard link -> $PX4_OFFBOARD_HOST ($PX4_OFFBOARD_IP):14540"
fi
if [ -n "${PX4_GCS_HOST:-}" ]; then
    PX4_GCS_IP=$(resolve4 "$PX4_GCS_HOST" 0)
    if [ -n "$PX4_GCS_IP" ]; then
        export PX4_GCS_IP
        log "GCS link -> $PX4_GCS_HOST ($PX4_GCS_IP):14550"
    else
        log "warning: cannot resolve PX4_GCS_HOST=$PX4_GCS_HOST; the GCS link keeps PX4's default"
    fi
fi

# A new working directory each start: no parameters.bson, so the airframe's defaults.
rootfs=$(mktemp -d "${TMPDIR:-/tmp}/px4-rootfs.XXXXXX")
log "model $PX4_SIM_MODEL (SYS_AUTOSTART $PX4_SYS_AUTOSTART), speed factor ${PX4_SIM_SPEED_FACTOR:-1}, rootfs $rootfs"

cd "$PX4_DIR"
# The data directory (last argument) must be absolute: px4 changes into the -w directory first and then links
# <rootfs>/etc to it; -s is then read through that link.
exec ./bin/px4 -d -s etc/init.d-posix/rcS -w "$rootfs" "$@" "$PX4_DIR/etc"
