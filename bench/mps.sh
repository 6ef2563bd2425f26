# Sourced by bench scripts (bench/layout_mps.sh, scripts/device.sh): an NVIDIA MPS control daemon of
# this user for a stretch of runs; the card's compute mode is left as it is.
#   mps_start PIPE_DIR LOG_DIR  starts one whose clients are this shell's children (exports
#                               CUDA_MPS_PIPE_DIRECTORY and CUDA_MPS_LOG_DIRECTORY), waits up to
#                               5 s for its control socket; returns 1, saying why, if it cannot
#   mps_stop                    quits it and unsets the two variables
mps_start() {
  command -v nvidia-cuda-mps-control >/dev/null || { echo "MPS: no nvidia-cuda-mps-control on this machine"; return 1; }
  export CUDA_MPS_PIPE_DIRECTORY=$1 CUDA_MPS_LOG_DIRECTORY=$2
  mkdir -p "$CUDA_MPS_PIPE_DIRECTORY" "$CUDA_MPS_LOG_DIRECTORY"
  if ! nvidia-cuda-mps-control -d; then
    echo "MPS: the daemon did not start"
    unset CUDA_MPS_PIPE_DIRECTORY CUDA_MPS_LOG_DIRECTORY
    return 1
  fi
  # the daemon may make its control socket after -d returns
  local _
  for _ in $(seq 50); do [ -S "$CUDA_MPS_PIPE_DIRECTORY/control" ] && break; sleep 0.1; done
}
mps_stop() {
  echo quit | nvidia-cuda-mps-control || true
  unset CUDA_MPS_PIPE_DIRECTORY CUDA_MPS_LOG_DIRECTORY
  sleep 1
}
