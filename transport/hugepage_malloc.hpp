// Transparent huge pages for glibc's malloc in processes that publish or receive large clouds.
//
// A 16-32 MB cloud sample lands in freshly mapped memory several times on its way (the writer's
// payload, the reader's reassembly payload, the decoded arrays) until the buffers are reused, and
// each first touch of a 4 KB page is a fault: that is why the first clouds of a run are the slow
// ones. glibc (>= 2.35) can back its large blocks with transparent huge pages
// (GLIBC_TUNABLES=glibc.malloc.hugetlb=1, needs THP 'madvise' or 'always'): one fault per 2 MB,
// which shortens the first clouds and lowers the CPU per cloud on both sides (docs/transport.md).
// The tunable is read only when a process starts, so a program that wants it re-executes itself
// once with it set.
#pragma once

#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <fstream>
#include <string>

namespace qdslam::transport {

// Call first thing in main(), before any thread exists. Re-executes the program (same pid, same
// arguments) with glibc.malloc.hugetlb=1 added to GLIBC_TUNABLES, unless it is already there,
// QDSLAM_MALLOC_HUGEPAGES=0 is set, the kernel has THP off ('never'), or the exec fails (then it
// simply returns: the setting is an optimisation, never a requirement).
inline void reexec_with_hugepage_malloc(char** argv) {
  if (argv == nullptr || argv[0] == nullptr) return;
  if (const char* off = std::getenv("QDSLAM_MALLOC_HUGEPAGES"); off != nullptr && std::strcmp(off, "0") == 0) return;
  const char* old = std::getenv("GLIBC_TUNABLES");
  const std::string tunables = old ? old : "";
  if (tunables.find("glibc.malloc.hugetlb") != std::string::npos) return;
  {
    std::ifstream thp("/sys/kernel/mm/transparent_hugepage/enabled");
    std::string modes;
    if (!std::getline(thp, modes) || modes.find("[never]") != std::string::npos) return;
  }
  const std::string value = tunables.empty() ? "glibc.malloc.hugetlb=1" : tunables + ":glibc.malloc.hugetlb=1";
  if (::setenv("GLIBC_TUNABLES", value.c_str(), 1) != 0) return;
  ::execv("/proc/self/exe", argv);
  // exec failed: carry on as we are, with the environment as it was.
  if (old) {
    ::setenv("GLIBC_TUNABLES", old, 1);
  } else {
    ::unsetenv("GLIBC_TUNABLES");
  }
}

// Whether this process runs with glibc's huge-page malloc (set by the re-execution above, or by
// the caller's environment): what the benchmarks record beside their figures.
inline bool hugepage_malloc_enabled() {
  const char* t = std::getenv("GLIBC_TUNABLES");
  return t != nullptr && std::string(t).find("glibc.malloc.hugetlb=1") != std::string::npos;
}

}  // namespace qdslam::transport
