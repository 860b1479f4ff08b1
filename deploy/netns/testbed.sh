#!/usr/bin/env bash
# A multi-host swarm on one machine: network namespaces as hosts, joined by veth pairs and a
# bridge; a zenoh router (TLS + user/password + access control) on host 0 (with ROUTERS=2, a
# second on host 1, linked to the first), then the agent hosts, each running ROBOTS_PER_HOST
# agents as zenoh clients of a router (agent host k of router k mod ROUTERS). Needs root and
# iproute2, openssl.
#
#   testbed.sh up        make the hosts, certificates and configs, start router and agents
#   testbed.sh wait      wait until every agent has exited; print their records' summary
#   testbed.sh cut N     take host N's link down (its side of the bridge)
#   testbed.sh heal N    bring it back up
#   testbed.sh exec N CMD...   run CMD on host N (e.g. a zenoh client of your own)
#   testbed.sh status    what is running and configured
#   testbed.sh down      stop what it started, by pid, and delete what it made, by name
#
# Everything it makes lives in namespaces it creates (addresses 10.77.0.0/24 exist only in
# there; the root namespace gets no interface, address or route) and is named with a unique
# prefix (sw + 6 random hex digits), recorded with every pid in $STATE/state so that `down`
# removes exactly that. Settings (environment):
#   STATE      state folder (default: /tmp/swarm-testbed; `up` refuses an existing one)
#   AGENTS     number of agent hosts (default 2)     SWARM_ID  swarm id (default lab)
#   ROBOTS_PER_HOST  agents on each agent host (default 1): host k runs robotK*R..robotK*R+R-1
#   ROUTERS    1 (default) or 2 linked routers on hosts 0 and 1; agent hosts follow them
#   MAP, SEED, TIME_LIMIT, MODE   the trial (default bands, 1, 60, exchange)
#   START      "agents" (default: router and agents), "router" (router only), "none"
#   SWARM      the swarm command (default: the repository's .venv/bin/swarm, else `swarm`)
#   AGENT_ARGS extra arguments for every `swarm agent`
#   EXTRA_IDS  comma-separated agent ids to give credentials beside robot0.. (e.g. test nodes)
#
# The swarm's credentials (`swarm keys`: roster.json and one robotK.key per agent) are made into
# $STATE/etc/keys at `up`; agent robotI gets robotI.key and the roster (here: their paths).
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$HERE/../.." && pwd)"
STATE="${STATE:-${TMPDIR:-/tmp}/swarm-testbed}"
SUBNET=10.77.0
PORT=7447

die() { echo "testbed: $*" >&2; exit 1; }

swarm_cmd() {
  if [[ -n "${SWARM:-}" ]]; then echo "$SWARM"
  elif [[ -x "$ROOT/.venv/bin/swarm" ]]; then echo "$ROOT/.venv/bin/swarm"
  else command -v swarm || die "no swarm command (set SWARM)"; fi
}

# state file: KEY VALUE lines (prefix, ns, pid NAME PID)
st() { echo "$*" >> "$STATE/state"; }
st_get() { awk -v k="$1" '$1 == k { $1 = ""; sub(/^ /, ""); print }' "$STATE/state" 2>/dev/null; }
need_state() { [[ -f "$STATE/state" ]] || die "no testbed in $STATE (run: testbed.sh up)"; }
prefix() { st_get prefix; }
host_ns() { echo "$(prefix)-h$1"; }

check_tools() {
  [[ $EUID -eq 0 ]] || die "needs root (network namespaces)"
  for tool in ip openssl; do command -v "$tool" >/dev/null || die "needs $tool"; done
}

make_network() {
  local p="$1" hosts="$2" sw="$1-sw" i ns
  ip netns add "$sw"; st ns "$sw"
  ip -n "$sw" link set lo up
  ip -n "$sw" link add br0 type bridge
  ip -n "$sw" link set br0 up
  for ((i = 0; i < hosts; i++)); do
    ns="$p-h$i"
    ip netns add "$ns"; st ns "$ns"
    ip -n "$ns" link set lo up
    # the veth pair is made inside the namespaces: it never appears in the root namespace
    ip -n "$ns" link add eth0 type veth peer name "s$i" netns "$sw"
    ip -n "$sw" link set "s$i" master br0 up
    ip -n "$ns" addr add "$SUBNET.$((i + 1))/24" dev eth0
    ip -n "$ns" link set eth0 up
  done
}

make_secrets() {
  local d="$STATE/etc"
  mkdir -p "$d"; chmod 700 "$d"
  (
    cd "$d"
    openssl req -x509 -newkey rsa:2048 -nodes -keyout ca.key -out ca.pem -days 2 \
      -subj "/CN=swarm testbed CA $(prefix)" 2>/dev/null
    openssl req -newkey rsa:2048 -nodes -keyout router.key -out router.csr \
      -subj "/CN=swarm-router" 2>/dev/null
    printf '%s\n' "subjectAltName=IP:$SUBNET.1,IP:$SUBNET.2,DNS:swarm-router" "basicConstraints=CA:FALSE" \
      "keyUsage=digitalSignature,keyEncipherment" "extendedKeyUsage=serverAuth" > router.ext
    openssl x509 -req -in router.csr -CA ca.pem -CAkey ca.key -CAcreateserial -days 2 \
      -extfile router.ext -out router.pem 2>/dev/null
    rm -f router.csr ca.srl
    # the agents' login, and a login the access-control list gives no rights (for checks)
    echo "robot:$(openssl rand -hex 16)" > credentials.txt
    echo "stranger:$(openssl rand -hex 16)" >> credentials.txt
    chmod 600 ./*.key credentials.txt
  )
  # the swarm's own credentials: who may speak for which robot (signed messages, wire v4)
  local ids="" i
  for ((i = 0; i < $2; i++)); do ids+="robot$i,"; done
  "$(swarm_cmd)" keys --ids "${ids}${EXTRA_IDS:-}" --out "$d/keys" > /dev/null
}

# deploy/zenoh/*.json5 with this testbed's paths, addresses, swarm id and password
make_configs() {
  local d="$STATE/etc" swarm_id="$1" password
  password="$(awk -F: '$1 == "robot" { print $2 }' "$d/credentials.txt")"
  for name in router client peer; do
    sed -e "s#/etc/swarm/zenoh/#$d/#g" -e "s#swarm/lab/#swarm/$swarm_id/#g" \
      -e "s#\"tls/0.0.0.0:7447\"#\"tls/$SUBNET.1:$PORT\"#" \
      -e "s#\"tls/10.77.0.1:7447\"#\"tls/$SUBNET.1:$PORT\"#" \
      -e "s#CHANGE-ME#$password#" "$ROOT/deploy/zenoh/$name.json5" > "$d/$name.json5"
  done
  # the second router: listens on host 1, connects to the first with the agents' login (the
  # first router's access control lets that login route the swarm's keys); its clients connect
  # to it
  sed -e "s#\"tls/$SUBNET.1:$PORT\"#\"tls/$SUBNET.2:$PORT\"#" \
    -e "s#connect: { endpoints: \[\] }#connect: { endpoints: [\"tls/$SUBNET.1:$PORT\"] }#" \
    -e "s#^\( *\)dictionary_file: \(.*\)#\1dictionary_file: \2 user: \"robot\", password: \"$password\",#" \
    "$d/router.json5" > "$d/router1.json5"
  sed -e "s#\"tls/$SUBNET.1:$PORT\"#\"tls/$SUBNET.2:$PORT\"#" "$d/client.json5" > "$d/client1.json5"
}

# start NAME HOST CMD...: in host HOST's namespace, own session, output to $STATE/NAME.log
start() {
  local name="$1" host="$2"; shift 2
  ip netns exec "$(host_ns "$host")" setsid "$@" > "$STATE/$name.log" 2>&1 < /dev/null &
  local pid=$!
  st pid "$name" "$pid"
  echo "$pid"
}

wait_router() {
  local log="$STATE/${1:-router}.log" end=$((SECONDS + 60))
  until grep -q "listening on" "$log" 2>/dev/null; do
    ((SECONDS < end)) || die "router did not come up: $(tail -3 "$log")"
    sleep 0.1
  done
}

cmd_up() {
  check_tools
  [[ -e "$STATE/state" ]] && die "$STATE already holds a testbed (testbed.sh down first)"
  local agents="${AGENTS:-2}" swarm_id="${SWARM_ID:-lab}" swarm i p
  local per_host="${ROBOTS_PER_HOST:-1}" routers="${ROUTERS:-1}" robots host r cfg
  ((agents >= 1 && agents <= 8)) || die "AGENTS must be 1..8"
  ((per_host >= 1 && agents * per_host <= 64)) || die "ROBOTS_PER_HOST must be 1..64/AGENTS"
  ((routers == 1 || routers == 2)) || die "ROUTERS must be 1 or 2"
  robots=$((agents * per_host))
  swarm="$(swarm_cmd)"
  mkdir -p "$STATE/out"
  p="sw$(openssl rand -hex 3)"
  : > "$STATE/state"
  st prefix "$p"; st swarm_id "$swarm_id"; st agents "$agents"; st routers "$routers"
  trap 'echo "testbed: set-up failed; tearing down" >&2; cmd_down >&2' ERR
  make_network "$p" $((agents + routers))
  make_secrets "$p" "$robots"
  make_configs "$swarm_id"
  local what="${START:-agents}"
  if [[ "$what" != none ]]; then
    start router 0 "$swarm" router --config "$STATE/etc/router.json5" > /dev/null
    wait_router router
    if ((routers == 2)); then
      start router1 1 "$swarm" router --config "$STATE/etc/router1.json5" > /dev/null
      wait_router router1
    fi
  fi
  if [[ "$what" == agents ]]; then
    for ((i = 0; i < robots; i++)); do
      host=$((i / per_host)); r=$((host % routers)); cfg="client.json5"
      ((r == 1)) && cfg="client1.json5"
      # shellcheck disable=SC2086
      start "robot$i" $((host + routers)) "$swarm" agent --robot "$i" --swarm-id "$swarm_id" \
        --zenoh-mode client --zenoh-config "$STATE/etc/$cfg" \
        --key "$STATE/etc/keys/robot$i.key" --roster "$STATE/etc/keys/roster.json" \
        --expect-peers $((robots - 1)) --out "$STATE/out" --mode "${MODE:-exchange}" \
        --map "${MAP:-bands}" --seed "${SEED:-1}" --time-limit "${TIME_LIMIT:-60}" \
        ${AGENT_ARGS:-} > /dev/null
    done
  fi
  trap - ERR
  echo "testbed $p up in $STATE: $routers router(s) at tls/$SUBNET.1..$routers:$PORT," \
    "$agents agent host(s) of $per_host robot(s)"
}

alive() { [[ -n "$1" ]] && kill -0 "$1" 2>/dev/null; }

cmd_wait() {
  need_state
  local timeout="${1:-600}" end name pid
  end=$((SECONDS + timeout))
  while read -r name pid; do
    [[ "$name" == robot* ]] || continue
    while alive "$pid"; do
      ((SECONDS < end)) || die "timeout waiting for $name"
      sleep 0.2
    done
  done < <(st_get pid)
  python3 - "$STATE"/out/robot*.json <<'PY'
import json, sys
for path in sys.argv[1:]:
    try:
        r = json.load(open(path))
    except (OSError, ValueError):
        continue
    print(f"robot{r['robot']}: {r['status']}, goals {len(r['goal_times'])}/{r['goals']}, "
          f"sim {r['sim_time']:.1f} s, wall {r['wall_time']:.1f} s, adopted {r['trees_adopted']}")
PY
}

link() {
  need_state
  [[ "$2" =~ ^[0-9]+$ ]] || die "usage: testbed.sh $1 HOST"
  ip -n "$(prefix)-sw" link set "s$2" "$3"
  echo "host $2 link $3 at $(date +%s.%N)"
}

cmd_exec() {
  need_state
  local host="$1"; shift
  exec ip netns exec "$(host_ns "$host")" "$@"
}

cmd_status() {
  need_state
  local name pid ns
  echo "testbed $(prefix) in $STATE"
  while read -r name pid; do
    if alive "$pid"; then echo "  $name pid $pid running"; else echo "  $name pid $pid exited"; fi
  done < <(st_get pid)
  while read -r ns; do
    if ip netns list | grep -qw "$ns"; then
      echo "  netns $ns: $(ip -n "$ns" -br addr | tr '\n' ';')"
    else
      echo "  netns $ns: gone"
    fi
  done < <(st_get ns)
}

cmd_down() {
  [[ -f "$STATE/state" ]] || { echo "testbed: nothing in $STATE"; return 0; }
  local name pid ns end left
  # our processes: the pids we started (each leads its own session), then anything still
  # inside the namespaces we made
  while read -r name pid; do
    alive "$pid" && kill -TERM -- "-$pid" 2>/dev/null || true
  done < <(st_get pid)
  end=$((SECONDS + 15))
  while :; do
    left=0
    while read -r name pid; do alive "$pid" && left=1; done < <(st_get pid)
    ((left && SECONDS < end)) || break
    sleep 0.2
  done
  while read -r name pid; do
    alive "$pid" && kill -KILL -- "-$pid" 2>/dev/null || true
  done < <(st_get pid)
  while read -r ns; do
    ip netns list | grep -qw "$ns" || continue
    for pid in $(ip netns pids "$ns" 2>/dev/null); do kill -KILL "$pid" 2>/dev/null || true; done
  done < <(st_get ns)
  sleep 0.1
  while read -r ns; do
    ip netns list | grep -qw "$ns" && ip netns del "$ns"
  done < <(st_get ns)
  mv "$STATE/state" "$STATE/state.down"
  echo "testbed $(awk '$1 == "prefix" { print $2 }' "$STATE/state.down") down"
}

case "${1:-}" in
  up) cmd_up ;;
  wait) shift; cmd_wait "$@" ;;
  cut) link cut "${2:-}" down ;;
  heal) link heal "${2:-}" up ;;
  exec) shift; [[ $# -ge 2 ]] || die "usage: testbed.sh exec HOST CMD..."; cmd_exec "$@" ;;
  status) cmd_status ;;
  down) cmd_down ;;
  *) sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 2 ;;
esac
