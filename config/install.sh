#!/usr/bin/env bash
# Installs the preshape daemons into a prefix: the binaries (bin/), the configuration with the
# task procedure and the hand URDFs it names (etc/), and the systemd units (lib/systemd/system/,
# or --unit-dir) with the installed paths filled in.
#
#   config/install.sh [--prefix DIR] [--unit-dir DIR] [--user NAME] [--create-user] [--from DIR]
#
#   --prefix DIR    where to install (default /opt/preshape)
#   --unit-dir DIR  where the units go (default PREFIX/lib/systemd/system; /etc/systemd/system
#                   to have systemd find them without `systemctl link`)
#   --user NAME     the user both services run as (default preshape); both must share it, as they
#                   share iceoryx2's files
#   --create-user   create NAME as a system user if it does not exist (needs root)
#   --from DIR      take the binaries from DIR (default: build them with `cargo build --release`)
#
# An existing PREFIX/etc/preshape.toml (or procedure.toml) is kept; the shipped one is written
# beside it as preshape.toml.new. Safe to run again.
set -euo pipefail
src="$(cd "$(dirname "$0")/.." && pwd)"
prefix=/opt/preshape
unit_dir=""
user=preshape
create_user=0
from=""
die() { echo "install.sh: $*" >&2; exit 1; }
while [ $# -gt 0 ]; do
    case "$1" in
        --prefix) [ $# -ge 2 ] || die "--prefix needs a directory"; prefix="$2"; shift 2 ;;
        --unit-dir) [ $# -ge 2 ] || die "--unit-dir needs a directory"; unit_dir="$2"; shift 2 ;;
        --user) [ $# -ge 2 ] || die "--user needs a name"; user="$2"; shift 2 ;;
        --create-user) create_user=1; shift ;;
        --from) [ $# -ge 2 ] || die "--from needs a directory"; from="$2"; shift 2 ;;
        -h|--help) sed -n '2,19p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) die "unknown option $1 (see --help)" ;;
    esac
done
case "$prefix" in /*) ;; *) prefix="$(pwd)/$prefix" ;; esac
[ -n "$unit_dir" ] || unit_dir="$prefix/lib/systemd/system"
case "$user" in ''|*[!a-z0-9_-]*) die "--user $user: a user name is lower-case letters, digits, '_' and '-'" ;; esac
bins="preshape-planner preshape-bridge preshape-plan"
if [ -z "$from" ]; then
    (cd "$src" && cargo build --release --bins -p preshape-planner -p preshape-bridge)
    from="$src/target/release"
fi
for b in $bins; do
    [ -x "$from/$b" ] || die "--from $from: no executable $b there (build it first, or leave out --from)"
done

install -d "$prefix/bin" "$prefix/etc/robots" "$unit_dir"
for b in $bins; do
    install -m 0755 "$from/$b" "$prefix/bin/$b"
done
for f in preshape.toml procedure.toml; do
    if [ -e "$prefix/etc/$f" ] && ! cmp -s "$src/config/$f" "$prefix/etc/$f"; then
        install -m 0644 "$src/config/$f" "$prefix/etc/$f.new"
        echo "kept $prefix/etc/$f (yours); the shipped one is $prefix/etc/$f.new"
    else
        install -m 0644 "$src/config/$f" "$prefix/etc/$f"
    fi
done
install -m 0644 "$src"/config/robots/*.urdf "$prefix/etc/robots/"
for unit in preshape-bridge preshape-planner; do
    sed -e "s|@PREFIX@|$prefix|g" -e "s|@CONFDIR@|$prefix/etc|g" -e "s|@USER@|$user|g" \
        "$src/config/systemd/$unit.service.in" > "$unit_dir/$unit.service"
    chmod 0644 "$unit_dir/$unit.service"
done
if [ "$create_user" = 1 ] && ! id -u "$user" >/dev/null 2>&1; then
    [ "$(id -u)" -eq 0 ] || die "--create-user needs root"
    useradd --system --no-create-home --shell /usr/sbin/nologin "$user"
    echo "created system user $user"
fi

echo "installed preshape into $prefix (binaries in bin/, configuration in etc/), units in $unit_dir"
echo "next: systemctl link $unit_dir/preshape-bridge.service $unit_dir/preshape-planner.service   (not needed for /etc/systemd/system)"
echo "      systemctl daemon-reload && systemctl enable --now preshape-bridge preshape-planner"
