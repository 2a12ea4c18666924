#!/usr/bin/env bash
# A throw-away Ceph RADOS Gateway for the S3 tests: one monitor, one memstore OSD and radosgw
# (Debian's ceph-mon, ceph-osd, radosgw; no systemd, no mgr), everything under DIR.
#   rgw_server.sh start DIR   -> prints KEY=VALUE lines (also in DIR/env): S3_ENDPOINT,
#                                S3_ACCESS_KEY, S3_SECRET_KEY, S3_REGION, S3_BUCKET (created)
#   rgw_server.sh stop DIR    -> SIGKILL from the pid files, then removes DIR
#   rgw_server.sh stop-rgw DIR / start-rgw DIR -> only the gateway (an outage in a test)
set -euo pipefail

cmd=${1:?usage: rgw_server.sh start|stop|stop-rgw|start-rgw DIR}
dir=${2:?usage: rgw_server.sh start|stop|stop-rgw|start-rgw DIR}
conf=$dir/ceph.conf

free_port() {
  python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'
}

kill_pidfile() {
  local f=$1
  [ -f "$f" ] || return 0
  local pid
  pid=$(cat "$f" 2>/dev/null || true)
  [ -n "$pid" ] && kill -KILL "$pid" 2>/dev/null || true
  rm -f "$f"
}

wait_rgw() { # the gateway answers HTTP on its port
  local endpoint=$1
  for _ in $(seq 1 300); do
    if python3 - "$endpoint" <<'PY' 2>/dev/null; then return 0; fi
import sys, urllib.request, urllib.error
try:
    urllib.request.urlopen(sys.argv[1] + "/", timeout=1)
except urllib.error.HTTPError:
    pass
PY
    sleep 0.1
  done
  echo "rgw_server: radosgw did not answer on $endpoint (see $dir/log)" >&2
  return 1
}

start_rgw() {
  radosgw -c "$conf" -n client.rgw
  # shellcheck disable=SC1091
  . "$dir/env"
  wait_rgw "$S3_ENDPOINT"
}

case $cmd in
start)
  mkdir -p "$dir"/{run,log,mon,osd/ceph-0,rgw}
  dir=$(cd "$dir" && pwd)
  conf=$dir/ceph.conf
  fsid=$(cat /proc/sys/kernel/random/uuid)
  mon_port=$(free_port)
  rgw_port=$(free_port)
  cat >"$conf" <<CONF
[global]
fsid = $fsid
mon host = [v2:127.0.0.1:$mon_port]
mon initial members = a
ms bind msgr1 = false
auth cluster required = cephx
auth service required = cephx
auth client required = cephx
keyring = $dir/keyring
run dir = $dir/run
admin socket = $dir/run/\$name.asok
pid file = $dir/run/\$name.pid
log file = $dir/log/\$name.log
mon data = $dir/mon/\$cluster-\$id
osd data = $dir/osd/\$cluster-\$id
osd objectstore = memstore
memstore device bytes = 1073741824
osd pool default size = 1
osd pool default min size = 1
osd pool default pg num = 1
osd pool default pgp num = 1
osd pool default pg autoscale mode = off
osd crush chooseleaf type = 0
mon allow pool size one = true
mon warn on pool no redundancy = false
mon max pg per osd = 1000
paxos propose interval = 0.01
paxos min wait = 0.01
mon osd report timeout = 900
osd heartbeat grace = 300
[client.rgw]
rgw frontends = beast endpoint=127.0.0.1:$rgw_port
rgw data = $dir/rgw
rgw enable usage log = false
CONF
  ceph-authtool --create-keyring "$dir/keyring" --gen-key -n mon. --cap mon 'allow *' >/dev/null
  ceph-authtool "$dir/keyring" --gen-key -n client.admin --cap mon 'allow *' --cap osd 'allow *' \
    --cap mgr 'allow *' >/dev/null
  ceph-authtool "$dir/keyring" --gen-key -n osd.0 --cap mon 'allow profile osd' \
    --cap osd 'allow *' --cap mgr 'allow profile osd' >/dev/null
  ceph-authtool "$dir/keyring" --gen-key -n client.rgw --cap mon 'allow rw' --cap osd 'allow rwx' \
    --cap mgr 'allow rw' >/dev/null
  monmaptool --create --fsid "$fsid" --addv a "[v2:127.0.0.1:$mon_port]" "$dir/monmap" >/dev/null
  ceph-mon -c "$conf" --mkfs -i a --monmap "$dir/monmap" --keyring "$dir/keyring" 2>>"$dir/log/setup.log"
  ceph-mon -c "$conf" -i a
  osd_uuid=$(cat /proc/sys/kernel/random/uuid)
  ceph -c "$conf" osd new "$osd_uuid" 0 >/dev/null
  ceph-osd -c "$conf" -i 0 --mkfs --osd-uuid "$osd_uuid" 2>>"$dir/log/setup.log"
  ceph-osd -c "$conf" -i 0 2>>"$dir/log/setup.log"
  access=KXTEST$(python3 -c 'import secrets; print(secrets.token_hex(7).upper())')
  secret=$(python3 -c 'import secrets; print(secrets.token_urlsafe(30))')
  cat >"$dir/env" <<ENV
S3_ENDPOINT=http://127.0.0.1:$rgw_port
S3_ACCESS_KEY=$access
S3_SECRET_KEY=$secret
S3_REGION=us-east-1
S3_BUCKET=kxtest
ENV
  start_rgw
  radosgw-admin -c "$conf" -n client.admin user create --uid=kxtest --display-name=kxtest \
    --access-key="$access" --secret-key="$secret" >/dev/null 2>>"$dir/log/setup.log"
  # curl sends no payload hash by itself; RGW refuses the signature without one
  curl -sf --aws-sigv4 aws:amz:us-east-1:s3 --user "$access:$secret" -X PUT \
    -H "x-amz-content-sha256: $(printf '' | sha256sum | cut -d' ' -f1)" \
    "http://127.0.0.1:$rgw_port/kxtest" >/dev/null
  cat "$dir/env"
  ;;
stop)
  for f in "$dir"/run/*.pid; do kill_pidfile "$f"; done
  rm -rf "$dir"
  ;;
stop-rgw)
  kill_pidfile "$dir/run/client.rgw.pid"
  ;;
start-rgw)
  start_rgw
  ;;
*)
  echo "rgw_server: unknown command $cmd" >&2
  exit 2
  ;;
esac
