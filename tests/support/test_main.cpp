// Test entry point: traps invalid floating-point operations so a NaN stops the test at the
// instruction that makes it, instead of surfacing later as a wrong number.
#include <cfenv>

#include <gtest/gtest.h>

int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);
  feenableexcept(FE_INVALID | FE_DIVBYZERO);
  return RUN_ALL_TESTS();
}
