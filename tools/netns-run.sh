#!/usr/bin/env bash
# Run one command in a private network namespace whose loopback carries IPv4 multicast, so
# that python-can's udp_multicast bus connects processes without touching the host's network.
#
#     tools/netns-run.sh COMMAND [ARG...]
#
#     G=239.74.163.2
#     tools/netns-run.sh bash -c "gimbal-emulator -i udp_multicast -c $G & sleep 1;
#         gimbal-controller run --config emulator -i udp_multicast -c $G --arm --duration 1 --json; wait"
#
# Inside the namespace: `lo` is up and `224.0.0.0/4` is routed to it (udp_multicast needs
# both, and an IPv4 group such as 239.74.163.2: the default IPv6 group never delivers on
# lo). The namespace has no other interface and disappears with its last process. As root
# it is `unshare --net`; otherwise `unshare --user --map-root-user --net`, where the kernel
# allows unprivileged user namespaces.
#
# Exit status: COMMAND's; 125 when the namespace cannot be made (no unshare or ip, not
# permitted), with the reason on stderr.
set -euo pipefail

if [[ $# -eq 0 || "$1" == "-h" || "$1" == "--help" ]]; then
    sed -n '2,19s/^# \{0,1\}//p' "$0"
    [[ $# -eq 0 ]] && exit 2 || exit 0
fi

if [[ "${NETNS_RUN_INSIDE:-}" != "1" ]]; then
    for tool in unshare ip; do
        if ! command -v "$tool" >/dev/null 2>&1; then
            echo "netns-run: '$tool' not found (apt-get install -y util-linux iproute2)" >&2
            exit 125
        fi
    done
    if [[ "$(id -u)" == "0" ]]; then
        flags=(--net)
    else
        flags=(--user --map-root-user --net)
    fi
    if ! err=$(unshare "${flags[@]}" true 2>&1); then
        echo "netns-run: cannot create a network namespace (unshare ${flags[*]}): $err" >&2
        exit 125
    fi
    NETNS_RUN_INSIDE=1 exec unshare "${flags[@]}" -- "$0" "$@"
fi

if ! err=$({ ip link set lo up && ip route add 224.0.0.0/4 dev lo; } 2>&1); then
    echo "netns-run: cannot set up multicast on lo in the namespace: $err" >&2
    exit 125
fi
unset NETNS_RUN_INSIDE
exec "$@"
