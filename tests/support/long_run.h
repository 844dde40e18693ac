#pragma once
// Long physics runs and the sanitizer pass. `make test` runs the suite twice: optimised, then
// under AddressSanitizer + UndefinedBehaviorSanitizer (BF_SANITIZED), where the numeric loops
// run about 30 times slower. A test that steps a scene for tens of seconds there starts with
// BF_LONG_RUN(): it is skipped in the sanitized pass only, whose shorter tests reach the same
// code (fracture, plasticity, contact, threads), and still runs, with every assertion, in the
// optimised pass.
#include <gtest/gtest.h>

#ifdef BF_SANITIZED
#define BF_LONG_RUN() \
  GTEST_SKIP() << "a long run: left to the optimised pass of make test (too slow under the sanitizers)"
#else
#define BF_LONG_RUN() static_cast<void>(0)
#endif
