/* No contraction of a * b + c into a fused multiply-add: every source of the standalone FMUs includes this
 * header before its code, so that the C keeps each rounding of the Python cores (the same bits). C99's
 * pragma; GCC ignores it (and contracts in its GNU modes), so GCC gets its own. Not enough against
 * -ffp-contract=fast (Clang's overrides the pragma): build without it. */
#ifndef FRACIMP_FP_H
#define FRACIMP_FP_H
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC optimize("fp-contract=off")
#else
#pragma STDC FP_CONTRACT OFF
#endif
#endif
