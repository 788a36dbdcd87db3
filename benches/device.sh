#!/usr/bin/env bash
# One prepared benchmark run for a GPU machine (or lavapipe), in two steps:
#
#   benches/device.sh build            # here (needs cargo): builds every bench in release and
#                                      # copies the executables into .device-bin/ (git-ignored)
#   benches/device.sh run [--quick] [--out FILE] [--skip NAME,...]
#                                      # there or here: needs only .device-bin/ and a Vulkan
#                                      # driver; runs kernels, mano, infer (tiny, and full unless
#                                      # --quick), render, fit and train, and writes every
#                                      # `name value unit` line, prefixed by the bench's name and
#                                      # preceded by the adapter, into FILE (default
#                                      # device-results.txt); each bench's whole output goes to
#                                      # FILE.d/NAME.log.
#
# A bare GPU machine without the Vulkan loader: unpack Debian's loader packages carried in
# .gl/ first (the device tool's README says how to fetch them); `run` does it when .gl/ holds
# .deb files and `ldconfig -p` lists no libvulkan. The NVIDIA ICD is used when present.
# On a CPU adapter (llvmpipe) pass --quick: smaller sizes and fewer iterations, minutes in all.
set -euo pipefail
cd "$(dirname "$0")/.."

BIN=.device-bin
BENCHES=(kernels mano infer render fit train)

build() {
  mkdir -p "$BIN"
  # Every bench target's executable, from cargo's JSON messages.
  cargo bench --no-run --message-format=json 2>/dev/null |
    python3 -c '
import json, shutil, sys
for line in sys.stdin:
    try:
        m = json.loads(line)
    except ValueError:
        continue
    t = m.get("target", {})
    if (m.get("reason") == "compiler-artifact" and "bench" in t.get("kind", [])
            and m.get("executable") and t["name"] in sys.argv[2:]):
        shutil.copy(m["executable"], sys.argv[1] + "/" + t["name"])
        print("built", t["name"])
' "$BIN" "${BENCHES[@]}"
  for b in "${BENCHES[@]}"; do
    [[ -x "$BIN/$b" ]] || { echo "device.sh: bench $b was not built" >&2; exit 1; }
    # Symbols off: the device tool carries at most 64 MiB with the working tree.
    if command -v strip >/dev/null; then strip "$BIN/$b"; fi
  done
  du -sh "$BIN"
}

vulkan_loader() {
  if ! ldconfig -p 2>/dev/null | grep -q 'libvulkan\.so\.1'; then
    if compgen -G ".gl/*.deb" >/dev/null; then
      echo "== unpacking the carried Vulkan loader packages (.gl/)"
      for f in .gl/*.deb; do dpkg -x "$f" /; done
      ldconfig
    else
      echo "device.sh: no Vulkan loader (libvulkan.so.1) and no .gl/*.deb to unpack" >&2
      exit 1
    fi
  fi
  local icd=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
  if [[ -f $icd && -z ${VK_DRIVER_FILES:-} ]]; then
    export VK_DRIVER_FILES=$icd
  fi
  export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp/hopgpu-xdg-$(id -u)}"
  mkdir -p -m 700 "$XDG_RUNTIME_DIR"
}

run() {
  local quick=0 out=device-results.txt skip=""
  while [[ $# -gt 0 ]]; do
    case $1 in
      --quick) quick=1 ;;
      --out) out=$2; shift ;;
      --skip) skip=$2; shift ;;
      -h|--help) sed -n '2,20p' "$0"; exit 0 ;;
      *) echo "device.sh run: unknown argument $1" >&2; exit 2 ;;
    esac
    shift
  done
  vulkan_loader
  local logs="$out.d"
  mkdir -p "$logs"
  : >"$out"
  local q=()
  [[ $quick == 1 ]] && q=(quick)
  local t0=$SECONDS
  for b in "${BENCHES[@]}"; do
    if [[ ",$skip," == *",$b,"* ]]; then
      echo "$b skipped" | tee -a "$out"
      continue
    fi
    [[ -x "$BIN/$b" ]] || { echo "device.sh: $BIN/$b missing (run \`benches/device.sh build\` first)" >&2; exit 1; }
    local args=("${q[@]}")
    case $b in
      infer) [[ $quick == 0 ]] && args+=(full) ;;
      fit) [[ $quick == 1 ]] && args+=(samples 1 preset hopgpu-tuned) ;;
      train) [[ $quick == 1 ]] && args+=(batches 8) ;;
    esac
    echo "== $b ${args[*]}"
    local s=$SECONDS
    # A bench that fails is reported and the rest still run.
    if "$BIN/$b" "${args[@]}" >"$logs/$b.log" 2>&1; then
      echo "$b status ok"
    else
      echo "$b status failed (see $logs/$b.log)"
    fi | tee -a "$out"
    # The adapter once, then each `name value unit` line (a name, then a number).
    if ! grep -q '^adapter' "$out"; then
      grep -m1 -i '^adapter' "$logs/$b.log" | tee -a "$out" || true
    fi
    grep -E '^[A-Za-z0-9_./@-]+:? +-?[0-9][0-9.e+-]* +[^ ]' "$logs/$b.log" |
      grep -vi '^adapter' | sed "s/^/$b /" | tee -a "$out" || true
    echo "$b seconds $((SECONDS - s)) s" | tee -a "$out"
  done
  echo "total seconds $((SECONDS - t0)) s" | tee -a "$out"
  echo "results in $out (logs in $logs/)"
}

case ${1:-} in
  build) build ;;
  run) shift; run "$@" ;;
  *) sed -n '2,20p' "$0"; exit 2 ;;
esac
