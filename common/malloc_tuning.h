// Process-wide allocator setting for programs that handle large buffers (images, tensors).
#pragma once

#include <malloc.h>

#include <climits>

namespace d3vo {

// Keeps large allocations on the heap instead of mmap/munmap for each: with glibc's defaults,
// buffers of 32 MB and more are returned to the system on free and page-fault on every reuse
// (libtorch training steps run 3-4x slower). Call first thing in main().
inline void KeepLargeAllocationsMapped() {
  mallopt(M_MMAP_THRESHOLD, 1 << 30);
  mallopt(M_TRIM_THRESHOLD, INT_MAX);
}

}  // namespace d3vo
