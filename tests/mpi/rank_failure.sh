#!/usr/bin/env bash
# A rank whose step is not finite ends the whole job (MPI_Abort) naming its rank and the step,
# and the checkpoint written before stays byte for byte. Usage: rank_failure.sh MPIEXEC TEST_BINARY
set -u
out=$("$1" --oversubscribe -np 2 "$2" --gtest_also_run_disabled_tests \
      --gtest_filter='*DISABLED_NonFiniteStepOnOneRankEndsTheJob' 2>&1)
rc=$?
run=$(sed -n 's/^run folder: //p' <<<"$out" | head -1)
[ -n "$run" ] && trap 'rm -rf "$(dirname "$run")"' EXIT
fail() { printf '%s\n' "$out"; echo "FAILED: $*"; exit 1; }
[ "$rc" -ne 0 ] || fail "the job ended with status 0"
[ -n "$run" ] || fail "the test did not reach its failing run"
# The poisoned first convolution leaves the loss finite (a minimum over sources skips NaN) and
# the gradient not: rank 1 finds the op, rank 0 (whose own step is finite) waits to be ended.
grep -qF "vkdba: rank 1 of 2: step 2 (on this rank's share of the batch): the gradient is not finite" <<<"$out" ||
  fail "no message naming rank 1, the step and the non-finite gradient"
grep -qF "the forward of node 'encoder.conv1'" <<<"$out" || fail "the message does not name the op"
! grep -qF "vkdba: rank 0 of 2:" <<<"$out" || fail "rank 0 reported too"
cmp -s "$run/checkpoint.safetensors" "$run/checkpoint.safetensors.kept" || fail "the step-1 checkpoint changed"
echo "ok: rank 1 ended the job (status $rc) naming itself; the step-1 checkpoint is unchanged"
