// The .qdvoc file: a fixed little-endian header, the nodes, their centres and the word weights
// as raw arrays (loading is a few memcpy, no parsing), and a checksum of all before it.
#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <fstream>
#include <map>
#include <mutex>
#include <string>

#include "core/base/error.hpp"
#include "core/place/vocabulary.hpp"

namespace qdslam {

static_assert(std::endian::native == std::endian::little, "the .qdvoc layout is written as in memory (little-endian)");

namespace {

constexpr char kMagic[8] = {'Q', 'D', 'V', 'O', 'C', 0, 0, 0};
constexpr std::uint32_t kVersion = 1;

struct Header {
  char magic[8];
  std::uint32_t version;
  std::uint32_t branching;
  std::uint32_t levels;
  std::uint32_t num_nodes;
  std::uint32_t num_words;
  std::uint32_t weighting;  // 0 = tf-idf with L1-normalised vectors (the only one so far)
};
static_assert(sizeof(Header) == 32);
static_assert(sizeof(Vocabulary::Node) == 12);

// FNV-1a over the file's bytes taken as little-endian 64-bit words, then the tail bytes one by
// one: word-wise it costs an eighth of the byte-wise multiplications, which matter at the size of
// a vocabulary. Fed section by section, so that load() can read each array straight into its vector.
class Checksum {
 public:
  void update(const void* data, std::size_t n) {
    const auto* p = static_cast<const std::uint8_t*>(data);
    while (n > 0 && pending_ > 0) {
      word_[pending_++] = *p++;
      --n;
      if (pending_ == 8) {
        mix(word_);
        pending_ = 0;
      }
    }
    for (; n >= 8; n -= 8, p += 8) mix(p);
    if (n > 0) {  // fewer than 8 bytes left, and none pending: the loop above stops on a full word
      std::memcpy(word_, p, n);
      pending_ = n;
    }
  }
  std::uint64_t finish() const {
    std::uint64_t h = h_;
    for (std::size_t i = 0; i < pending_; ++i) h = (h ^ word_[i]) * kPrime;
    return h;
  }

 private:
  static constexpr std::uint64_t kPrime = 0x100000001b3ull;
  void mix(const std::uint8_t* p) {
    std::uint64_t w;
    std::memcpy(&w, p, 8);
    h_ = (h_ ^ w) * kPrime;
  }
  std::uint64_t h_ = 0xcbf29ce484222325ull;
  std::uint8_t word_[8] = {};
  std::size_t pending_ = 0;
};

std::size_t payload_size(std::uint64_t nodes, std::uint64_t words) {
  return static_cast<std::size_t>(nodes * (sizeof(Vocabulary::Node) + kDescriptorBytes) + words * sizeof(float));
}

IoError fail(const std::string& name, const std::string& why) { return IoError(name + ": " + why); }

// Checks the header of a file of `size` bytes (those available, `size` >= 32 or not).
void check_header(const std::uint8_t* first, std::size_t size, const std::string& name, Header& h) {
  if (size < sizeof(Header)) {
    if (size >= 5 && std::memcmp(first, kMagic, 5) != 0) throw fail(name, "not a qdslam vocabulary (no QDVOC magic)");
    throw fail(name, "truncated vocabulary file (" + std::to_string(size) + " bytes, the header alone has 32)");
  }
  std::memcpy(&h, first, sizeof h);
  if (std::memcmp(h.magic, kMagic, sizeof kMagic) != 0) throw fail(name, "not a qdslam vocabulary (no QDVOC magic)");
  if (h.version != kVersion)
    throw fail(name, "unsupported vocabulary version " + std::to_string(h.version) + " (this build reads version " +
                         std::to_string(kVersion) + ")");
  if (h.weighting != 0) throw fail(name, "unknown word weighting " + std::to_string(h.weighting));
  if (h.num_nodes == 0 || h.num_words == 0 || h.num_words > h.num_nodes)
    throw fail(name, "inconsistent header: " + std::to_string(h.num_nodes) + " nodes, " + std::to_string(h.num_words) +
                         " words");
  const std::size_t expected = sizeof h + payload_size(h.num_nodes, h.num_words) + sizeof(std::uint64_t);
  if (size < expected)
    throw fail(name, "truncated vocabulary file (" + std::to_string(size) + " bytes, expected " +
                         std::to_string(expected) + ")");
  if (size > expected)
    throw fail(name, "vocabulary file has " + std::to_string(size - expected) + " bytes of trailing data");
}

}  // namespace

std::vector<std::uint8_t> Vocabulary::serialize() const {
  Header h{};
  std::memcpy(h.magic, kMagic, sizeof kMagic);
  h.version = kVersion;
  h.branching = static_cast<std::uint32_t>(branching_);
  h.levels = static_cast<std::uint32_t>(levels_);
  h.num_nodes = static_cast<std::uint32_t>(nodes_.size());
  h.num_words = static_cast<std::uint32_t>(weights_.size());
  std::vector<std::uint8_t> out(sizeof h + payload_size(nodes_.size(), weights_.size()) + sizeof(std::uint64_t));
  std::uint8_t* p = out.data();
  auto put = [&p](const void* src, std::size_t n) {
    if (n) std::memcpy(p, src, n);
    p += n;
  };
  put(&h, sizeof h);
  put(nodes_.data(), nodes_.size() * sizeof(Node));
  put(centres_.data(), centres_.size());
  put(weights_.data(), weights_.size() * sizeof(float));
  Checksum sum;
  sum.update(out.data(), static_cast<std::size_t>(p - out.data()));
  const std::uint64_t value = sum.finish();
  put(&value, sizeof value);
  return out;
}

Vocabulary Vocabulary::deserialize(std::span<const std::uint8_t> bytes, const std::string& name) {
  Header h;
  check_header(bytes.data(), bytes.size(), name, h);
  Vocabulary v;
  v.branching_ = static_cast<int>(h.branching);
  v.levels_ = static_cast<int>(h.levels);
  const std::uint8_t* p = bytes.data() + sizeof h;
  v.nodes_.resize(h.num_nodes);
  std::memcpy(v.nodes_.data(), p, h.num_nodes * sizeof(Node));
  p += h.num_nodes * sizeof(Node);
  v.centres_.assign(p, p + static_cast<std::size_t>(h.num_nodes) * kDescriptorBytes);
  p += static_cast<std::size_t>(h.num_nodes) * kDescriptorBytes;
  v.weights_.resize(h.num_words);
  std::memcpy(v.weights_.data(), p, h.num_words * sizeof(float));
  p += h.num_words * sizeof(float);
  Checksum sum;
  sum.update(bytes.data(), static_cast<std::size_t>(p - bytes.data()));
  std::uint64_t stored;
  std::memcpy(&stored, p, sizeof stored);
  if (sum.finish() != stored) throw fail(name, "checksum mismatch (corrupted vocabulary file)");
  v.validate(name);
  return v;
}

// A checksum only proves the bytes are as written; this proves the tree cannot send a descent
// out of bounds or into a loop.
void Vocabulary::validate(const std::string& name) const {
  auto fail = [&name](const std::string& why) { throw IoError(name + ": inconsistent vocabulary tree: " + why); };
  if (branching_ < 2 || branching_ > 64 || levels_ < 1 || levels_ > 12)
    fail("branching " + std::to_string(branching_) + " / levels " + std::to_string(levels_) + " out of range");
  const std::size_t n = nodes_.size();
  std::vector<int> depth(n, -1);
  std::vector<char> word_seen(weights_.size(), 0);
  depth[0] = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const Node& node = nodes_[i];
    if (depth[i] < 0) fail("node " + std::to_string(i) + " has no parent");
    if (node.num_children == 0) {
      if (node.word >= weights_.size() || word_seen[node.word])
        fail("leaf " + std::to_string(i) + " has a bad word id");
      word_seen[node.word] = 1;
      continue;
    }
    if (node.word != kNoWord) fail("inner node " + std::to_string(i) + " has a word id");
    if (node.num_children > static_cast<std::uint32_t>(branching_) || node.first_child <= i ||
        static_cast<std::size_t>(node.first_child) + node.num_children > n)
      fail("node " + std::to_string(i) + " has bad children");
    if (depth[i] + 1 > levels_) fail("node " + std::to_string(i) + " lies deeper than the levels");
    for (std::uint32_t c = node.first_child; c < node.first_child + node.num_children; ++c) {
      if (depth[c] >= 0) fail("node " + std::to_string(c) + " has two parents");
      depth[c] = depth[i] + 1;
    }
  }
  for (const char s : word_seen)
    if (!s) fail("a word has no leaf");
  for (const float w : weights_)
    if (!(w >= 0.0f) || !std::isfinite(w)) fail("a word weight is negative or not finite");
}

void Vocabulary::save(const std::filesystem::path& file) const {
  if (empty()) throw InputError("Vocabulary::save: the vocabulary is empty (" + file.string() + ")");
  const std::vector<std::uint8_t> bytes = serialize();
  std::ofstream out(file, std::ios::binary | std::ios::trunc);
  if (!out) throw IoError(file.string() + ": cannot open for writing");
  out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  out.close();
  if (!out) throw IoError(file.string() + ": write failed");
}

// Reads each array straight into its vector: staging the file in a buffer first would touch every
// page twice, and first-touch page faults, not the copying, are most of the cost of a load.
Vocabulary Vocabulary::load(const std::filesystem::path& file) {
  const std::string name = file.string();
  std::ifstream in(file, std::ios::binary | std::ios::ate);
  if (!in) throw IoError(name + ": cannot open vocabulary file");
  const std::streamoff size = in.tellg();
  if (size < 0) throw IoError(name + ": cannot read vocabulary file");
  in.seekg(0);
  std::uint8_t head[sizeof(Header)] = {};
  const std::size_t head_bytes = std::min<std::size_t>(sizeof head, static_cast<std::size_t>(size));
  if (!in.read(reinterpret_cast<char*>(head), static_cast<std::streamsize>(head_bytes)))
    throw IoError(name + ": cannot read vocabulary file");
  Header h;
  check_header(head, static_cast<std::size_t>(size), name, h);

  Vocabulary v;
  v.branching_ = static_cast<int>(h.branching);
  v.levels_ = static_cast<int>(h.levels);
  v.nodes_.resize(h.num_nodes);
  v.centres_.resize(static_cast<std::size_t>(h.num_nodes) * kDescriptorBytes);
  v.weights_.resize(h.num_words);
  std::uint64_t stored = 0;
  Checksum sum;
  sum.update(head, sizeof head);
  auto read = [&](void* dst, std::size_t n, bool hashed) {
    if (!in.read(static_cast<char*>(dst), static_cast<std::streamsize>(n)))
      throw IoError(name + ": cannot read vocabulary file");
    if (hashed) sum.update(dst, n);
  };
  read(v.nodes_.data(), v.nodes_.size() * sizeof(Node), true);
  read(v.centres_.data(), v.centres_.size(), true);
  read(v.weights_.data(), v.weights_.size() * sizeof(float), true);
  read(&stored, sizeof stored, false);
  if (sum.finish() != stored) throw fail(name, "checksum mismatch (corrupted vocabulary file)");
  v.validate(name);
  return v;
}

std::filesystem::path resolve_vocabulary(const std::string& setting, const std::string& key) {
  if (setting != "shipped") return setting;
  for (const char* candidate : {QDSLAM_VOCABULARY_INSTALLED, QDSLAM_VOCABULARY_SOURCE})
    if (std::filesystem::exists(candidate)) return candidate;
  throw IoError(key + " 'shipped': the vocabulary is in neither " + QDSLAM_VOCABULARY_INSTALLED + " nor " +
                QDSLAM_VOCABULARY_SOURCE +
                "; name a .qdvoc file, or set it to \"\" (relocalisation then ranks keyframes by thumbnails and "
                "loop closing is off)");
}

std::shared_ptr<const Vocabulary> load_shared_vocabulary(const std::filesystem::path& file) {
  static std::mutex mutex;
  static std::map<std::filesystem::path, std::weak_ptr<const Vocabulary>> loaded;
  const std::filesystem::path key = std::filesystem::weakly_canonical(file);
  std::lock_guard lock(mutex);
  if (auto held = loaded[key].lock()) return held;
  auto fresh = std::make_shared<const Vocabulary>(Vocabulary::load(file));
  loaded[key] = fresh;
  return fresh;
}

}  // namespace qdslam
