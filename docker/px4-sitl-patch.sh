#!/bin/sh
# Build-time patch of PX4's generated ROMFS: let the environment choose the partner IP of two MAVLink links.
#   sh px4-sitl-patch.sh <build/px4_sitl_default/etc>
#
# Why: PX4 v1.15.4's etc/init.d-posix/px4-rc.mavlink starts the offboard (API) link with
#     mavlink start -x -u $udp_offboard_port_local -r 4000000 -f -m onboard -o $udp_offboard_port_remote
# and reads no environment variable for its destination: the mavlink module then sends to 127.0.0.1
# (Mavlink::init_udp) and moves to another address only when a packet arrives from it first. PX4_SIM_HOST_ADDR
# exists in v1.15.4, but only px4-rc.simulator reads it, for the simulator_mavlink TCP link (port 4560), which SIH
# does not use. What v1.15.4 does support is `mavlink start -t <partner IPv4>` (inet_aton: an address, not a host
# name), so this appends `${PX4_OFFBOARD_IP:+-t $PX4_OFFBOARD_IP}` to that line, and `${PX4_GCS_IP:+-t ...}` to the
# GCS link's (port 18570 -> 14550). rcS runs under /bin/sh with PX4's environment, so the entrypoint sets these
# variables (from host names it resolves); left unset, each line is upstream's.
# The lines are matched exactly: if upstream changes them, this fails instead of silently doing nothing.
set -eu

etc=${1:?usage: px4-sitl-patch.sh ETC_DIR}
f="$etc/init.d-posix/px4-rc.mavlink"

offboard='mavlink start -x -u $udp_offboard_port_local -r 4000000 -f -m onboard -o $udp_offboard_port_remote'
gcs='mavlink start -x -u $udp_gcs_port_local -r 4000000 -f'

for line in "$offboard" "$gcs"; do
    if [ "$(grep -cxF -- "$line" "$f")" != 1 ]; then
        echo "px4-sitl-patch: expected exactly one line '$line' in $f" >&2
        exit 1
    fi
done

awk -v offboard="$offboard" -v gcs="$gcs" '
    $0 == offboard { print $0 " ${PX4_OFFBOARD_IP:+-t $PX4_OFFBOARD_IP}"; next }
    $0 == gcs      { print $0 " ${PX4_GCS_IP:+-t $PX4_GCS_IP}"; next }
    { print }
' "$f" >"$f.patched"
cat "$f.patched" >"$f"
rm -f "$f.patched"
echo "px4-sitl-patch: $f now honours PX4_OFFBOARD_IP and PX4_GCS_IP"

# SIH quad (airframe 10040): no rangefinder aiding of the height. v1.15's default conditional range aid
# (EKF2_RNG_CTRL 1) fuses SIH's rangefinder as a height while the quad hovers low and slow, and its bias estimate
# random-walks with the true height: the local z held 1 m while the vehicle went 0.1-2.6 m. rcS sources
# <airframe>.post after the airframe's defaults.
post="$etc/init.d-posix/airframes/10040_sihsim_quadx.post"
mkdir -p "$(dirname "$post")"
printf 'param set EKF2_RNG_CTRL 0\n' >"$post"
echo "px4-sitl-patch: $post sets EKF2_RNG_CTRL 0"
