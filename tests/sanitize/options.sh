# Sanitizer run-time options of the clang ASan + UBSan build (build-fuzz/),
# sourced by scripts/fuzz.sh (the harnesses) and scripts/test.sh (the suite
# under the sanitizers). Any report ends the process with an error: ASan
# halts on the first error, UBSan checks are built -fno-sanitize-recover.
# Suppressions, each with its reason: lsan.supp (leaks inside libraries we
# do not build), ubsan.supp. A variable already set is kept.
fwvr_sanitize_dir="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
export ASAN_OPTIONS="${ASAN_OPTIONS:-halt_on_error=1:detect_leaks=1:allocator_may_return_null=0}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-halt_on_error=1:print_stacktrace=1:suppressions=$fwvr_sanitize_dir/ubsan.supp}"
export LSAN_OPTIONS="${LSAN_OPTIONS:-suppressions=$fwvr_sanitize_dir/lsan.supp:print_suppressions=0}"
