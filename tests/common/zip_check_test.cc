// The zip checksum verification of model files and checkpoints, on archives built byte by byte.
#include "common/zip_check.h"

#include <gtest/gtest.h>
#include <libdeflate.h>

#include <fstream>
#include <string>
#include <vector>

#include "common/error.h"
#include "tests/test_util.h"

namespace d3vo {
namespace {

void Put16(std::string* s, uint32_t v) {
  s->push_back(static_cast<char>(v & 0xff));
  s->push_back(static_cast<char>((v >> 8) & 0xff));
}
void Put32(std::string* s, uint32_t v) {
  Put16(s, v & 0xffff);
  Put16(s, v >> 16);
}

struct Entry {
  std::string name, contents;
  bool deflate = false;
};

// A zip archive as the format defines it: local headers with the data, the central directory, the
// end record.
std::string BuildZip(const std::vector<Entry>& entries) {
  std::string zip, directory;
  for (const Entry& e : entries) {
    std::string data = e.contents;
    if (e.deflate) {
      libdeflate_compressor* c = libdeflate_alloc_compressor(6);
      std::string out(libdeflate_deflate_compress_bound(c, e.contents.size()), '\0');
      out.resize(libdeflate_deflate_compress(c, e.contents.data(), e.contents.size(), out.data(), out.size()));
      libdeflate_free_compressor(c);
      data = out;
    }
    const uint32_t crc = Crc32(e.contents.data(), e.contents.size());
    const uint32_t offset = static_cast<uint32_t>(zip.size());
    Put32(&zip, 0x04034b50);
    Put16(&zip, 20), Put16(&zip, 0), Put16(&zip, e.deflate ? 8 : 0), Put16(&zip, 0), Put16(&zip, 0);
    Put32(&zip, crc), Put32(&zip, static_cast<uint32_t>(data.size())), Put32(&zip, static_cast<uint32_t>(e.contents.size()));
    Put16(&zip, static_cast<uint32_t>(e.name.size())), Put16(&zip, 0);
    zip += e.name + data;
    Put32(&directory, 0x02014b50);
    Put16(&directory, 20), Put16(&directory, 20), Put16(&directory, 0), Put16(&directory, e.deflate ? 8 : 0);
    Put16(&directory, 0), Put16(&directory, 0);
    Put32(&directory, crc), Put32(&directory, static_cast<uint32_t>(data.size()));
    Put32(&directory, static_cast<uint32_t>(e.contents.size()));
    Put16(&directory, static_cast<uint32_t>(e.name.size())), Put16(&directory, 0), Put16(&directory, 0);
    Put16(&directory, 0), Put16(&directory, 0), Put32(&directory, 0), Put32(&directory, offset);
    directory += e.name;
  }
  const uint32_t directory_offset = static_cast<uint32_t>(zip.size());
  zip += directory;
  Put32(&zip, 0x06054b50);
  Put16(&zip, 0), Put16(&zip, 0), Put16(&zip, static_cast<uint32_t>(entries.size()));
  Put16(&zip, static_cast<uint32_t>(entries.size()));
  Put32(&zip, static_cast<uint32_t>(directory.size())), Put32(&zip, directory_offset), Put16(&zip, 0);
  return zip;
}

TEST(ZipCheck, AWholeArchivePassesAndEveryKindOfDamageIsNamed) {
  testing::TempDir dir;
  const std::string weights(5000, '\x01');
  const std::vector<Entry> entries = {{"archive/data.pkl", "a pickle of records"},
                                      {"archive/data/0", weights},
                                      {"archive/code/x.py", std::string(3000, 'x') + "def f(): pass", true}};
  const std::string zip = BuildZip(entries);
  const std::string path = dir.Write("good.zip", zip);
  EXPECT_NO_THROW(VerifyZipArchive(path, "model file"));
  const std::vector<ZipEntry> listed = ReadZipDirectory(path, "model file");
  ASSERT_EQ(listed.size(), 3u);
  EXPECT_EQ(listed[1].name, "archive/data/0");
  EXPECT_EQ(zip.substr(listed[1].data_offset, listed[1].compressed), weights);
  EXPECT_EQ(listed[2].method, 8);

  // A flipped bit in a stored entry and in a deflated one: the entry is named.
  std::string flipped = zip;
  flipped[listed[1].data_offset + 2500] ^= 0x04;
  EXPECT_THROW_WITH(VerifyZipArchive(dir.Write("bit.zip", flipped), "model file"), IoError,
                    "entry 'archive/data/0' fails its CRC32 check");
  std::string deflated = zip;
  deflated[listed[2].data_offset + 3] ^= 0x01;
  EXPECT_THROW_WITH(VerifyZipArchive(dir.Write("deflated.zip", deflated), "model file"), IoError, "archive/code/x.py");
  // Cut short, emptied, not a zip at all.
  EXPECT_THROW_WITH(VerifyZipArchive(dir.Write("cut.zip", zip.substr(0, zip.size() - 30)), "checkpoint"), IoError,
                    "is not a whole checkpoint");
  EXPECT_THROW_WITH(VerifyZipArchive(dir.Write("empty.zip", ""), "model file"), IoError, "0 bytes");
  EXPECT_THROW_WITH(VerifyZipArchive(dir.Write("text.zip", std::string(100, 'x')), "model file"), IoError,
                    "no zip directory");
  // A directory that points past the data.
  std::string moved = zip;
  moved[listed[1].directory_header + 42] = '\x7f';
  EXPECT_THROW_WITH(VerifyZipArchive(dir.Write("moved.zip", moved), "model file"), IoError, "archive/data/0");
}

}  // namespace
}  // namespace d3vo
