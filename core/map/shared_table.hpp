// An id-keyed table whose copies share their entries: what map snapshots are made of.
//
// Entries live in fixed chunks of consecutive ids, each chunk and each entry immutable and held by
// std::shared_ptr. Copying a table copies one pointer per chunk (not the entries), and changing an
// entry rebuilds only its chunk's pointer array, so a snapshot of a large map costs what changed
// since the last one plus a pointer per kChunk ids (issue: "snapshots whose cost does not grow with
// the map"). Ids are the map's dense, increasing keyframe / landmark ids; iteration is in id order.
//
// A copy marks every chunk it shares as shared; a writer (insert_or_assign, erase) replaces a shared
// chunk by its own copy before changing it, so a copy never sees a later write. Writing one table
// from two threads, or copying it while another thread writes it, is a race like with any container;
// copying a table nobody writes (a published snapshot) is safe from any thread.
#pragma once

#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <iterator>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace qdslam {

template <class V>
class SharedTable {
 public:
  using Id = std::uint32_t;
  using value_type = std::pair<const Id, V>;
  // Ids per chunk: small enough that rebuilding a chunk's pointers is cheap, large enough that a
  // copy of a table of 10^5 landmarks is a few thousand pointers.
  static constexpr std::size_t kChunk = 64;

 private:
  struct Chunk {
    Chunk() = default;
    Chunk(const Chunk& other) : slots(other.slots), used(other.used) {}  // a new chunk is not shared
    std::array<std::shared_ptr<const value_type>, kChunk> slots;
    std::size_t used = 0;
    // Set by the first table copy that shares the chunk; atomic because readers of a published
    // snapshot may copy it (setting it again) while the owner checks it.
    std::atomic<bool> shared{false};
  };

 public:
  class const_iterator {
   public:
    using iterator_category = std::forward_iterator_tag;
    using value_type = SharedTable::value_type;
    using difference_type = std::ptrdiff_t;
    using pointer = const value_type*;
    using reference = const value_type&;

    const_iterator() = default;
    reference operator*() const { return *table_->chunks_[chunk_]->slots[slot_]; }
    pointer operator->() const { return table_->chunks_[chunk_]->slots[slot_].get(); }
    const_iterator& operator++() {
      ++slot_;
      settle();
      return *this;
    }
    const_iterator operator++(int) {
      const_iterator old = *this;
      ++*this;
      return old;
    }
    friend bool operator==(const const_iterator& a, const const_iterator& b) {
      return a.chunk_ == b.chunk_ && a.slot_ == b.slot_;
    }

   private:
    friend class SharedTable;
    const_iterator(const SharedTable* table, std::size_t chunk, std::size_t slot)
        : table_(table), chunk_(chunk), slot_(slot) {}
    // Moves forward to the next occupied slot, or to end (chunk_ == chunk count, slot_ == 0).
    void settle() {
      const auto& chunks = table_->chunks_;
      while (chunk_ < chunks.size()) {
        const Chunk* c = chunks[chunk_].get();
        if (c) {
          while (slot_ < kChunk && !c->slots[slot_]) ++slot_;
          if (slot_ < kChunk) return;
        }
        ++chunk_;
        slot_ = 0;
      }
    }
    const SharedTable* table_ = nullptr;
    std::size_t chunk_ = 0, slot_ = 0;
  };
  using iterator = const_iterator;

  SharedTable() = default;
  SharedTable(const SharedTable& other) : chunks_(other.chunks_), size_(other.size_) { mark_shared(); }
  SharedTable& operator=(const SharedTable& other) {
    if (this != &other) {
      chunks_ = other.chunks_;
      size_ = other.size_;
      mark_shared();
    }
    return *this;
  }
  SharedTable(SharedTable&&) noexcept = default;
  SharedTable& operator=(SharedTable&&) noexcept = default;

  const_iterator begin() const {
    const_iterator it(this, 0, 0);
    it.settle();
    return it;
  }
  const_iterator end() const { return const_iterator(this, chunks_.size(), 0); }
  std::size_t size() const { return size_; }
  bool empty() const { return size_ == 0; }

  const_iterator find(Id id) const { return get(id) ? const_iterator(this, id / kChunk, id % kChunk) : end(); }
  std::size_t count(Id id) const { return get(id) ? 1 : 0; }
  // The entry's value, or nullptr.
  const V* get(Id id) const {
    const std::size_t c = id / kChunk;
    if (c >= chunks_.size() || !chunks_[c]) return nullptr;
    const auto& p = chunks_[c]->slots[id % kChunk];
    return p ? &p->second : nullptr;
  }
  const V& at(Id id) const {
    if (const V* v = get(id)) return *v;
    throw std::out_of_range("SharedTable: no entry with id " + std::to_string(id));
  }

  // Sets the entry of `id` (a new immutable entry; copies of the table keep the old one).
  void insert_or_assign(Id id, V value) {
    Chunk& c = own(id / kChunk);
    auto& slot = c.slots[id % kChunk];
    if (!slot) {
      ++c.used;
      ++size_;
    }
    slot = std::make_shared<const value_type>(id, std::move(value));
  }
  // Replaces the entry of `id`, if there is one, by a copy changed by f(V&); false if there is none.
  template <class F>
  bool modify(Id id, F&& f) {
    const V* old = get(id);
    if (!old) return false;
    V value = *old;
    f(value);
    insert_or_assign(id, std::move(value));
    return true;
  }
  // modify() on every entry.
  template <class F>
  void modify_all(F&& f) {
    std::vector<Id> ids;
    ids.reserve(size_);
    for (const auto& entry : *this) ids.push_back(entry.first);
    for (Id id : ids) modify(id, f);
  }
  // Removes the entry of `id` if there is one.
  void erase(Id id) {
    const std::size_t ci = id / kChunk;
    if (ci >= chunks_.size() || !chunks_[ci] || !chunks_[ci]->slots[id % kChunk]) return;
    Chunk& c = own(ci);
    c.slots[id % kChunk].reset();
    --size_;
    if (--c.used == 0) chunks_[ci].reset();
  }
  // Removes the entry an iterator points at; returns the iterator to the next one.
  const_iterator erase(const_iterator it) {
    const Id id = it->first;
    erase(id);
    const_iterator next(this, id / kChunk, id % kChunk + 1);
    next.settle();
    return next;
  }
  void clear() {
    chunks_.clear();
    size_ = 0;
  }

 private:
  // The chunk at index c, made private to this table first if a copy shares it.
  Chunk& own(std::size_t c) {
    if (c >= chunks_.size()) chunks_.resize(c + 1);
    auto& p = chunks_[c];
    if (!p) {
      p = std::make_shared<Chunk>();
    } else if (p->shared.load(std::memory_order_relaxed)) {
      p = std::make_shared<Chunk>(*p);  // copies kChunk pointers, not the entries
    }
    return *p;
  }
  void mark_shared() const {
    for (const auto& c : chunks_)
      if (c && !c->shared.load(std::memory_order_relaxed)) c->shared.store(true, std::memory_order_relaxed);
  }

  // Chunks are changed only through own(), which never changes one another table shares.
  std::vector<std::shared_ptr<Chunk>> chunks_;
  std::size_t size_ = 0;
};

}  // namespace qdslam
