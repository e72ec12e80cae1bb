#!/usr/bin/env bash
# The guest suite: boot a Linux kernel that has the CAN stack (vcan, can_raw, slcan) under QEMU
# and run tests/guest/ in it, on the host's own file system (virtme-ng), as root.
#   tests/guest/run.sh [PYTEST ARGS...]        (make guest)
# Installs what it needs: Debian packages (apt-get), Debian's kernel image and its modules
# (apt-get download, dpkg -x, placed under /lib/modules/VERSION), virtme-ng (a venv of its own).
# Downloads and images are kept in .guest-cache/ (ignored by git); the guest's files are in
# runs/guest/ (guest.log, junit.xml, figures.json, tests/: each test's directory). Exit status:
# the guest suite's.
# GUEST_KVM=auto|yes|no (default auto: KVM if a short probe boot finishes, else emulation).
set -euo pipefail
cd "$(dirname "$0")/../.."
root="$(pwd)"
cache="$root/.guest-cache"
out="$root/runs/guest"
vng_version="1.42"
memory="4G"
boot_limit="${GUEST_TIME_LIMIT:-2400}" # [s] the whole boot and suite; nothing may hang CI
mkdir -p "$cache"
note() { echo "guest: $*" >&2; }

# -- Debian packages: command -> package ----------------------------------------------------
declare -A needs=(
    [qemu-system-x86_64]=qemu-system-x86 [candump]=can-utils [slcand]=can-utils [socat]=socat
    [depmod]=kmod [mkfs.ext4]=e2fsprogs [ip]=iproute2 [findfs]=util-linux [udevadm]=udev
)
missing=()
for command in "${!needs[@]}"; do
    command -v "$command" >/dev/null 2>&1 || missing+=("${needs[$command]}")
done
# virtme-ng's initramfs needs a statically linked busybox; Debian's busybox is dynamic.
if [[ ! -f /bin/busybox ]] || ldd /bin/busybox >/dev/null 2>&1; then missing+=(busybox-static); fi
apt_updated=""
apt_update() { [[ -n "$apt_updated" ]] || { apt-get update -qq; apt_updated=1; }; }
if ((${#missing[@]})); then
    note "installing ${missing[*]}"
    apt_update
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
        $(printf '%s\n' "${missing[@]}" | sort -u) >/dev/null
fi

# -- the kernel: Debian's image and its modules, without installing the package -------------
if [[ ! -s "$cache/kernel-version" ]]; then
    apt_update
    package="$(apt-cache depends linux-image-amd64 | awk '/Depends: linux-image-/ {print $2; exit}')"
    [[ -n "$package" ]] || { note "no linux-image-amd64 in the apt lists"; exit 1; }
    note "downloading $package"
    rm -rf "$cache/kernel" "$cache"/linux-image-*.deb
    (cd "$cache" && apt-get download -qq "$package" 2>/dev/null)
    dpkg -x "$cache"/"$package"_*.deb "$cache/kernel"
    echo "${package#linux-image-}" >"$cache/kernel-version"
fi
version="$(cat "$cache/kernel-version")"
kernel="$cache/kernel/boot/vmlinuz-$version"
if [[ ! -f "/lib/modules/$version/modules.dep" ]]; then
    note "modules of $version into /lib/modules"
    mkdir -p /lib/modules
    cp -a "$cache/kernel/lib/modules/$version" /lib/modules/
    depmod "$version"
fi

# -- virtme-ng, in a venv of its own ----------------------------------------------------------
vng_env="$cache/virtme-ng-$vng_version"
if [[ ! -x "$vng_env/bin/vng" ]]; then
    note "installing virtme-ng $vng_version"
    python3 -m venv "$vng_env"
    "$vng_env/bin/python" -m pip install -q "virtme-ng==$vng_version"
fi
export PATH="$vng_env/bin:$PATH" # its virtme-run must be on PATH

# -- the project's venv, and what the guest reads from a disk instead of 9p -----------------
make -s .venv/.installed
# The guest sees the host's files read-only: Python's bytecode must exist before it boots.
.venv/bin/python -m compileall -q mecanum_hil mecanum controller firmware_sim deploy tests >/dev/null
MPLCONFIGDIR="$cache/matplotlib" .venv/bin/python -c 'import matplotlib.font_manager' 2>/dev/null
prefix="$(.venv/bin/python -c 'import sys; print(sys.base_prefix)')"
# Files over 9p cost a round trip each under emulation (a start-up of the stack reads
# thousands): the venv and the interpreter's prefix go to the guest as ext4 disk images.
image() { # NAME DIR [EXCLUDED SUBDIR...]: an image of DIR, made again when DIR changed
    local name="$1" dir="$2" stamp img="$cache/$1.img"
    shift 2
    stamp="$(find "$dir" -maxdepth 3 -newer "$img" -print -quit 2>/dev/null || true)"
    if [[ -f "$img" && -z "$stamp" ]]; then return; fi
    note "imaging $dir"
    local stage="$cache/stage-$name"
    rm -rf "$stage"
    cp -al "$dir" "$stage" 2>/dev/null || cp -a "$dir" "$stage"
    for excluded in "$@"; do rm -rf "${stage:?}/$excluded"; done
    local size_mb=$(($(du -sm "$stage" | cut -f1) * 5 / 4 + 64))
    rm -f "$img"
    mkfs.ext4 -q -F -L "mh-$name" -d "$stage" "$img" "${size_mb}M"
    rm -rf "$stage"
}
image venv .venv
disk() { echo "--qemu-opts=-drive file=$cache/$1.img,format=raw,if=virtio,readonly=on"; }
disks=("$(disk venv)")
if [[ "$prefix" != /usr && "$prefix" != /usr/local ]]; then
    image python "$prefix" lib/python3.11/site-packages lib/python3.11/test
    disks+=("$(disk python)")
else
    prefix=""
fi

# -- KVM where it works, emulation where it does not ----------------------------------------
boot=(vng --run "$kernel" --force-9p --cpus 2 --memory "$memory" --rwdir "$out")
kvm="${GUEST_KVM:-auto}"
if [[ "$kvm" == auto ]]; then
    kvm=no
    if [[ -s "$cache/kvm" ]]; then
        kvm="$(cat "$cache/kvm")"
    elif [[ -w /dev/kvm ]]; then
        note "probing KVM (a boot that does not end in 30 s means it does not work here)"
        mkdir -p "$out"
        if timeout 30 "${boot[@]}" --exec true </dev/null >/dev/null 2>&1; then kvm=yes; fi
        echo "$kvm" >"$cache/kvm"
    fi
fi
[[ "$kvm" == yes ]] || boot+=(--disable-kvm)

# -- the boot ---------------------------------------------------------------------------------
rm -rf "$out"
mkdir -p "$out"
: >"$out/pytest-args"
if (($#)); then printf '%q ' "$@" >"$out/pytest-args"; fi
note "booting $version (kvm: $kvm); the suite's files go to runs/guest/"
started=$(date +%s)
status=0
# QEMU writes the guest's output by opening /proc/self/fd/1 and /proc/self/fd/2 again, truncated
# (-chardev file,path=...): a file there (.ci/run > ci.log) lost what came before the boot, make
# test's output. Through a pipe nothing is truncated: cat appends where the caller's file stands.
# The guest's stderr joins its stdout (inside.sh sends the suite's to its stdout already).
timeout --kill-after=30 "$boot_limit" "${boot[@]}" "${disks[@]}" \
    --exec "bash $root/tests/guest/inside.sh $root $out ${prefix:-none}" </dev/null 2>&1 | cat \
    || status=$?
note "guest ended with status $status after $(($(date +%s) - started)) s"
if [[ $status -eq 124 || $status -eq 137 ]]; then
    note "the guest did not end within GUEST_TIME_LIMIT=$boot_limit s"
fi
exit "$status"
