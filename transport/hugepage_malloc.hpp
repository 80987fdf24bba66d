// Transparent huge pages for glibc's malloc in processes that publish or receive large clouds.
//
// A 16-32 MB cloud sample lands in freshly mapped memory several times on its way (the writer's
// payload, the reader's reassembly payload, the decoded arrays) until the buffers are reused. On the
// development VM a first touch costs ~20 us per 4 KB page, so the first two 1M-point clouds took
// 0.3-0.8 s. glibc (>= 2.35) can back its large blocks with transparent huge pages
// (GLIBC_TUNABLES=glibc.malloc.hugetlb=1, needs THP 'madvise' or 'always'): one fault per 2 MB.
// Measured here (qdslam-bench-dds at load ~9, docs/transport.md): the first two 1M-point clouds
// 70-253 ms instead of 90-302 ms, CPU per cloud ~30% lower in the publisher and ~20% in the
// subscriber. The tunable is read only when a process starts, so a program that wants it
// re-executes itself once with it set.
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

}  // namespace qdslam::transport
