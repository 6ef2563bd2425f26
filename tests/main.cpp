// GoogleTest entry point that brackets the suite with Kokkos initialisation.
//
// Each test process gets a temporary folder of its own (TMPDIR, which
// std::filesystem::temp_directory_path() and the child processes that tests start read), so that
// the tests' fixed file names do not collide when ctest runs several processes at once (ctest -j:
// the 1- and 2-thread variants of one test run the same code). The folder is removed at the end
// unless SEGFORCE_KEEP_TEST_TMP is set.
#include <Kokkos_Core.hpp>
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <string>
#include <system_error>
#include <unistd.h>

int main(int argc, char** argv) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path tmp = fs::temp_directory_path(ec) / ("segforce_tests_" + std::to_string(getpid()));
  const bool own_tmp = !ec && fs::create_directories(tmp, ec) && !ec;
  if (own_tmp) setenv("TMPDIR", tmp.c_str(), 1);
  int rc = 0;
  {
    Kokkos::ScopeGuard kokkos(argc, argv);
    ::testing::InitGoogleTest(&argc, argv);
    rc = RUN_ALL_TESTS();
  }
  if (own_tmp && !std::getenv("SEGFORCE_KEEP_TEST_TMP")) fs::remove_all(tmp, ec);
  return rc;
}
