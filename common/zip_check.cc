#include "common/zip_check.h"

#include <fcntl.h>
#include <libdeflate.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <memory>
#include <vector>

#include "common/error.h"
#include "common/files.h"

namespace d3vo {
namespace {

// The file mapped read-only (no copy of a 250 MB checkpoint in memory).
class MappedFile {
 public:
  MappedFile(const std::string& path, const std::string& what) {
    const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    D3VO_CHECK_AS(IoError, fd >= 0, "cannot read " << what << " " << path << ": " << std::strerror(errno));
    struct stat st {};
    if (::fstat(fd, &st) != 0) {
      const int error = errno;
      ::close(fd);
      D3VO_THROW(IoError, "cannot read " << what << " " << path << ": " << std::strerror(error));
    }
    size_ = static_cast<size_t>(st.st_size);
    if (size_ > 0) {
      void* data = ::mmap(nullptr, size_, PROT_READ, MAP_PRIVATE, fd, 0);
      const int error = errno;
      ::close(fd);
      D3VO_CHECK_AS(IoError, data != MAP_FAILED, "cannot read " << what << " " << path << ": " << std::strerror(error));
      data_ = static_cast<const unsigned char*>(data);
    } else {
      ::close(fd);
    }
  }
  ~MappedFile() {
    if (data_ != nullptr) ::munmap(const_cast<unsigned char*>(data_), size_);
  }
  MappedFile(const MappedFile&) = delete;
  MappedFile& operator=(const MappedFile&) = delete;
  const unsigned char* data() const { return data_; }
  size_t size() const { return size_; }

 private:
  const unsigned char* data_ = nullptr;
  size_t size_ = 0;
};

uint16_t U16(const unsigned char* p) { return static_cast<uint16_t>(p[0] | (p[1] << 8)); }
uint32_t U32(const unsigned char* p) {
  return static_cast<uint32_t>(p[0]) | (static_cast<uint32_t>(p[1]) << 8) | (static_cast<uint32_t>(p[2]) << 16) |
         (static_cast<uint32_t>(p[3]) << 24);
}
uint64_t U64(const unsigned char* p) { return U32(p) | (static_cast<uint64_t>(U32(p + 4)) << 32); }

constexpr uint32_t kEndOfDirectory = 0x06054b50;
constexpr uint32_t kZip64End = 0x06064b50;
constexpr uint32_t kZip64Locator = 0x07064b50;
constexpr uint32_t kDirectoryEntry = 0x02014b50;
constexpr uint32_t kLocalHeader = 0x04034b50;

}  // namespace

namespace {
// The directory of the mapped archive.
std::vector<ZipEntry> ParseDirectory(const MappedFile& file, const std::string& path, const std::string& what) {
  const unsigned char* data = file.data();
  const size_t size = file.size();
  const auto damaged = [&](const std::string& why) {
    D3VO_THROW(IoError, path << " is not a whole " << what << ": " << why
                             << " (truncated or damaged: copy or write it again)");
  };
  // The end-of-central-directory record: the last 22 bytes, or up to 64 KiB earlier with a comment.
  if (size < 22) damaged("it is only " + std::to_string(size) + " bytes long");
  size_t end = std::string::npos;
  const size_t lowest = size > 22 + 65535 ? size - 22 - 65535 : 0;
  for (size_t at = size - 22 + 1; at-- > lowest;) {
    if (U32(data + at) == kEndOfDirectory && at + 22 + U16(data + at + 20) == size) {
      end = at;
      break;
    }
  }
  if (end == std::string::npos) damaged("no zip directory at its end");
  uint64_t entries = U16(data + end + 10);
  uint64_t directory_size = U32(data + end + 12);
  uint64_t directory_offset = U32(data + end + 16);
  if (entries == 0xffff || directory_size == 0xffffffffu || directory_offset == 0xffffffffu) {
    // Zip64: the locator right before the record points at the 64-bit record.
    if (end < 20 || U32(data + end - 20) != kZip64Locator) damaged("a zip64 directory without its locator");
    const uint64_t record = U64(data + end - 20 + 8);
    if (record + 56 > size || U32(data + record) != kZip64End) damaged("a zip64 directory record out of place");
    entries = U64(data + record + 32);
    directory_size = U64(data + record + 40);
    directory_offset = U64(data + record + 48);
  }
  if (directory_offset + directory_size > end) damaged("its directory runs past the end of the file");
  if (entries == 0) damaged("an empty archive");
  std::vector<ZipEntry> result;
  size_t at = directory_offset;
  for (uint64_t k = 0; k < entries; ++k) {
    if (at + 46 > directory_offset + directory_size || U32(data + at) != kDirectoryEntry) {
      damaged("directory entry " + std::to_string(k + 1) + " of " + std::to_string(entries) + " is unreadable");
    }
    ZipEntry entry;
    entry.directory_header = at;
    entry.method = U16(data + at + 10);
    entry.crc = U32(data + at + 16);
    entry.compressed = U32(data + at + 20);
    entry.uncompressed = U32(data + at + 24);
    const size_t name_length = U16(data + at + 28), extra_length = U16(data + at + 30),
                 comment_length = U16(data + at + 32);
    entry.local_header = U32(data + at + 42);
    if (at + 46 + name_length + extra_length + comment_length > directory_offset + directory_size) {
      damaged("directory entry " + std::to_string(k + 1) + " runs past the directory");
    }
    entry.name = Printable(std::string(reinterpret_cast<const char*>(data + at + 46), name_length), 120);
    // Zip64 sizes and offset, in this order, for the fields that hold 0xffffffff.
    for (size_t e = at + 46 + name_length; e + 4 <= at + 46 + name_length + extra_length;) {
      const uint16_t id = U16(data + e), length = U16(data + e + 2);
      if (id == 0x0001) {
        size_t f = e + 4;
        const size_t stop = e + 4 + length;
        if (entry.uncompressed == 0xffffffffu && f + 8 <= stop) entry.uncompressed = U64(data + f), f += 8;
        if (entry.compressed == 0xffffffffu && f + 8 <= stop) entry.compressed = U64(data + f), f += 8;
        if (entry.local_header == 0xffffffffu && f + 8 <= stop) entry.local_header = U64(data + f), f += 8;
      }
      e += 4 + length;
    }
    const uint64_t local = entry.local_header;
    if (local + 30 > size || U32(data + local) != kLocalHeader) {
      damaged("entry '" + entry.name + "' is not where it says");
    }
    entry.data_offset = local + 30 + U16(data + local + 26) + U16(data + local + 28);
    if (entry.data_offset + entry.compressed > directory_offset) damaged("entry '" + entry.name + "' runs past its end");
    if (entry.method == 0 && entry.compressed != entry.uncompressed) {
      damaged("stored entry '" + entry.name + "' has two sizes");
    }
    result.push_back(std::move(entry));
    at += 46 + name_length + extra_length + comment_length;
  }
  return result;
}
}  // namespace

std::vector<ZipEntry> ReadZipDirectory(const std::string& path, const std::string& what) {
  const MappedFile file(path, what);
  return ParseDirectory(file, path, what);
}

uint32_t Crc32(const void* data, size_t size) { return static_cast<uint32_t>(libdeflate_crc32(0, data, size)); }

void VerifyZipArchive(const std::string& path, const std::string& what) {
  const MappedFile file(path, what);
  const std::vector<ZipEntry> entries = ParseDirectory(file, path, what);
  std::unique_ptr<libdeflate_decompressor, void (*)(libdeflate_decompressor*)> inflater(nullptr,
                                                                                        libdeflate_free_decompressor);
  std::vector<unsigned char> inflated;
  for (const ZipEntry& entry : entries) {
    const unsigned char* data = file.data() + entry.data_offset;
    uint32_t computed = 0;
    if (entry.method == 0) {
      computed = Crc32(data, entry.compressed);
    } else if (entry.method == 8) {
      if (!inflater) {
        inflater.reset(libdeflate_alloc_decompressor());
        D3VO_CHECK_AS(IoError, inflater != nullptr, "out of memory checking " << path);
      }
      inflated.resize(entry.uncompressed);
      size_t produced = 0;
      if (libdeflate_deflate_decompress(inflater.get(), data, entry.compressed, inflated.data(), inflated.size(),
                                        &produced) != LIBDEFLATE_SUCCESS ||
          produced != entry.uncompressed) {
        D3VO_THROW(IoError, path << " is damaged: its entry '" << entry.name << "' does not decompress; copy or write the "
                                 << what << " again");
      }
      computed = Crc32(inflated.data(), inflated.size());
    } else {
      D3VO_THROW(IoError, path << ": entry '" << entry.name << "' uses zip compression method " << entry.method
                               << ", which a d3vo " << what << " never does");
    }
    if (computed != entry.crc) {
      char numbers[64];
      std::snprintf(numbers, sizeof(numbers), "recorded %08x, computed %08x", entry.crc, computed);
      D3VO_THROW(IoError, path << " is damaged: its entry '" << entry.name << "' fails its CRC32 check (" << numbers
                               << "); copy or write the " << what << " again");
    }
  }
}

}  // namespace d3vo
