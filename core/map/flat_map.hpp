// A small ordered map in one sorted vector, for the few entries a landmark's observations hold
// (2 to a few dozen keyframes). Iteration, the hot path of local mapping (covisibility counts,
// bundle adjustment windows, culling), walks contiguous memory instead of a red-black tree; the
// order is std::map's (by key), so results do not depend on which container holds them.
// Unlike std::map, inserting or erasing invalidates iterators to other entries.
#pragma once

#include <algorithm>
#include <cstddef>
#include <stdexcept>
#include <utility>
#include <vector>

namespace qdslam {

template <class K, class V>
class FlatMap {
 public:
  using value_type = std::pair<K, V>;
  using iterator = typename std::vector<value_type>::iterator;
  using const_iterator = typename std::vector<value_type>::const_iterator;

  iterator begin() { return items_.begin(); }
  iterator end() { return items_.end(); }
  const_iterator begin() const { return items_.begin(); }
  const_iterator end() const { return items_.end(); }
  std::size_t size() const { return items_.size(); }
  bool empty() const { return items_.empty(); }

  iterator find(const K& key) {
    auto it = lower(key);
    return it != items_.end() && it->first == key ? it : items_.end();
  }
  const_iterator find(const K& key) const {
    auto it = lower(key);
    return it != items_.end() && it->first == key ? it : items_.end();
  }
  std::size_t count(const K& key) const { return find(key) != end() ? 1 : 0; }
  const V& at(const K& key) const {
    auto it = find(key);
    if (it == end()) throw std::out_of_range("FlatMap::at: no such key");
    return it->second;
  }
  V& operator[](const K& key) {
    auto it = lower(key);
    if (it == items_.end() || it->first != key) it = items_.insert(it, value_type(key, V{}));
    return it->second;
  }
  iterator erase(const_iterator it) { return items_.erase(it); }
  std::size_t erase(const K& key) {
    auto it = find(key);
    if (it == end()) return 0;
    items_.erase(it);
    return 1;
  }
  bool operator==(const FlatMap& o) const { return items_ == o.items_; }

 private:
  iterator lower(const K& key) {
    return std::lower_bound(items_.begin(), items_.end(), key,
                            [](const value_type& e, const K& k) { return e.first < k; });
  }
  const_iterator lower(const K& key) const {
    return std::lower_bound(items_.begin(), items_.end(), key,
                            [](const value_type& e, const K& k) { return e.first < k; });
  }

  std::vector<value_type> items_;
};

}  // namespace qdslam
