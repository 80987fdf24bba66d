// The .qdvoc file: round trip, and clear errors for damaged files.
#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <fstream>

#include "core/base/error.hpp"
#include "place_fixtures.hpp"

namespace qdslam {
namespace {

namespace fs = std::filesystem;

class VocabularyFile : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("qdslam_vocab_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  fs::path write(const std::string& name, const std::vector<std::uint8_t>& bytes) {
    const fs::path p = dir_ / name;
    std::ofstream(p, std::ios::binary)
        .write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
    return p;
  }

  // Expects load() to throw IoError whose message names the file and contains `what`.
  void expect_io_error(const fs::path& p, const std::string& what) {
    try {
      Vocabulary::load(p);
      ADD_FAILURE() << "no error for " << p;
    } catch (const IoError& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find(p.string()), std::string::npos) << msg;
      EXPECT_NE(msg.find(what), std::string::npos) << msg;
    }
  }

  fs::path dir_;
};

TEST_F(VocabularyFile, RoundTripGivesIdenticalTransforms) {
  const Vocabulary& v = test::small_vocabulary();
  const fs::path p = dir_ / "v.qdvoc";
  v.save(p);
  const Vocabulary w = Vocabulary::load(p);
  EXPECT_EQ(w.branching(), v.branching());
  EXPECT_EQ(w.levels(), v.levels());
  EXPECT_EQ(w.num_words(), v.num_words());
  EXPECT_EQ(w.num_nodes(), v.num_nodes());
  EXPECT_EQ(w.serialize(), v.serialize());
  for (unsigned s = 1; s <= 3; ++s) {
    const cv::Mat d = test::descriptors_of(test::textured_image(s));
    DirectIndex da, db;
    EXPECT_EQ(v.transform(d, 2, da), w.transform(d, 2, db));
    EXPECT_EQ(da, db);
  }
  // 44 bytes per node, 4 per word, 40 of header and checksum.
  EXPECT_EQ(fs::file_size(p), 40 + 44 * v.num_nodes() + 4 * v.num_words());
}

TEST_F(VocabularyFile, MissingFileIsAnIoError) { expect_io_error(dir_ / "none.qdvoc", "cannot open"); }

TEST_F(VocabularyFile, TruncatedFileIsAnIoError) {
  const auto bytes = test::small_vocabulary().serialize();
  expect_io_error(write("short.qdvoc", {bytes.begin(), bytes.begin() + 20}), "truncated");
  expect_io_error(write("cut.qdvoc", {bytes.begin(), bytes.end() - 100}), "truncated");
  expect_io_error(write("empty.qdvoc", {}), "truncated");
}

TEST_F(VocabularyFile, WrongMagicIsAnIoError) {
  auto bytes = test::small_vocabulary().serialize();
  bytes[0] = 'X';
  expect_io_error(write("magic.qdvoc", bytes), "QDVOC");
  expect_io_error(write("text.qdvoc", std::vector<std::uint8_t>(64, 'a')), "QDVOC");
}

TEST_F(VocabularyFile, WrongVersionIsAnIoError) {
  auto bytes = test::small_vocabulary().serialize();
  bytes[8] = 7;  // version, little-endian uint32 after the 8-byte magic
  expect_io_error(write("version.qdvoc", bytes), "unsupported vocabulary version 7");
}

TEST_F(VocabularyFile, CorruptedPayloadIsAnIoError) {
  auto bytes = test::small_vocabulary().serialize();
  bytes[bytes.size() / 2] ^= 0x40;
  expect_io_error(write("flip.qdvoc", bytes), "checksum");
  auto longer = test::small_vocabulary().serialize();
  longer.push_back(0);
  expect_io_error(write("long.qdvoc", longer), "trailing");
}

TEST_F(VocabularyFile, InconsistentTreeIsAnIoErrorEvenWithAValidChecksum) {
  // The root's first child pointed at the root itself, with the checksum recomputed:
  // deserialize() must reject the tree itself, not only damaged bytes.
  auto bytes = test::small_vocabulary().serialize();
  const std::uint32_t bad = 0;
  std::memcpy(bytes.data() + 32, &bad, 4);  // node 0 .first_child
  std::uint64_t h = 0xcbf29ce484222325ull;  // the file's checksum: FNV-1a over 64-bit words, then the tail bytes
  const std::size_t n = bytes.size() - 8;
  std::size_t i = 0;
  for (; i + 8 <= n; i += 8) {
    std::uint64_t w;
    std::memcpy(&w, bytes.data() + i, 8);
    h = (h ^ w) * 0x100000001b3ull;
  }
  for (; i < n; ++i) h = (h ^ bytes[i]) * 0x100000001b3ull;
  std::memcpy(bytes.data() + bytes.size() - 8, &h, 8);
  expect_io_error(write("tree.qdvoc", bytes), "inconsistent vocabulary tree");
}

}  // namespace
}  // namespace qdslam
