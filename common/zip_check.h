// Verifying a zip archive's stored checksums: the model files and checkpoints are zip archives (the
// layout torch::serialize writes) whose entries carry CRC32s that libtorch's reader does not check.
// A flipped bit in a weight would otherwise load and change every depth without a word.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace d3vo {

// One entry of a zip archive's central directory, with where its parts lie in the file.
struct ZipEntry {
  std::string name;              // Printable (bytes outside ASCII escaped).
  uint16_t method = 0;           // 0 stored, 8 deflated.
  uint32_t crc = 0;              // As recorded.
  uint64_t compressed = 0;       // Bytes of data in the file.
  uint64_t uncompressed = 0;     // Bytes once inflated.
  uint64_t data_offset = 0;      // Where the data starts.
  uint64_t local_header = 0;     // Offset of its local header (its CRC at +14).
  uint64_t directory_header = 0; // Offset of its central directory record (its CRC at +16).
};

// The entries of the zip archive `path`; IoError naming the file when its structure is damaged.
std::vector<ZipEntry> ReadZipDirectory(const std::string& path, const std::string& what);

// The CRC32 of zip (and PNG).
uint32_t Crc32(const void* data, size_t size);

// Checks that `path` is a whole zip archive and that every entry's data has the CRC32 its central
// directory records (stored and deflated entries). Throws IoError naming the file and, for a
// damaged entry, the entry: "<path> is damaged: entry 'x/data/3' fails its CRC32 check (...)".
// `what` names the kind of file in messages ("model file", "checkpoint").
void VerifyZipArchive(const std::string& path, const std::string& what);

}  // namespace d3vo
