// SharedTable: lookup, id-ordered iteration across chunks, erasure, and copies that share their
// entries yet never see a later write of the table they were copied from.
#include "core/map/shared_table.hpp"

#include <gtest/gtest.h>

#include <string>
#include <vector>

namespace qdslam {
namespace {

using Table = SharedTable<std::string>;
constexpr std::uint32_t kC = static_cast<std::uint32_t>(Table::kChunk);

std::vector<std::uint32_t> ids_of(const Table& t) {
  std::vector<std::uint32_t> ids;
  for (const auto& [id, v] : t) ids.push_back(id);
  return ids;
}

TEST(SharedTable, LookupAndIterationInIdOrderAcrossChunks) {
  Table t;
  EXPECT_TRUE(t.empty());
  EXPECT_EQ(t.begin(), t.end());
  for (std::uint32_t id : {5 * kC + 3, 0u, kC - 1, kC, 2u}) t.insert_or_assign(id, "v" + std::to_string(id));
  EXPECT_EQ(t.size(), 5u);
  EXPECT_EQ(ids_of(t), (std::vector<std::uint32_t>{0, 2, kC - 1, kC, 5 * kC + 3}));
  EXPECT_EQ(t.at(kC), "v" + std::to_string(kC));
  ASSERT_NE(t.get(2), nullptr);
  EXPECT_EQ(*t.get(2), "v2");
  EXPECT_EQ(t.get(1), nullptr);
  EXPECT_EQ(t.get(100 * kC), nullptr);  // beyond the last chunk
  EXPECT_EQ(t.count(0), 1u);
  EXPECT_EQ(t.count(3 * kC), 0u);  // a chunk never created
  EXPECT_THROW(t.at(7), std::out_of_range);
  EXPECT_EQ(t.find(kC - 1)->second, "v" + std::to_string(kC - 1));
  EXPECT_EQ(t.find(4), t.end());
  t.insert_or_assign(2, "two");
  EXPECT_EQ(t.size(), 5u);
  EXPECT_EQ(t.at(2), "two");
}

TEST(SharedTable, EraseKeepsTheRestAndEmptiesChunks) {
  Table t;
  for (std::uint32_t id = 0; id < 3 * kC; ++id) t.insert_or_assign(id, std::to_string(id));
  // Erase a whole middle chunk and every odd id, part of it through the iterator form.
  for (std::uint32_t id = kC; id < 2 * kC; ++id) t.erase(id);
  for (auto it = t.begin(); it != t.end();) it = it->first % 2 ? t.erase(it) : std::next(it);
  t.erase(12345);  // absent: nothing happens
  std::vector<std::uint32_t> expected;
  for (std::uint32_t id = 0; id < 3 * kC; id += 2)
    if (id < kC || id >= 2 * kC) expected.push_back(id);
  EXPECT_EQ(ids_of(t), expected);
  EXPECT_EQ(t.size(), expected.size());
  t.clear();
  EXPECT_TRUE(t.empty());
  EXPECT_EQ(ids_of(t), std::vector<std::uint32_t>{});
}

TEST(SharedTable, CopySharesEntriesAndIgnoresLaterWrites) {
  Table t;
  for (std::uint32_t id = 0; id < 4 * kC; ++id) t.insert_or_assign(id, std::to_string(id));
  const Table copy = t;
  EXPECT_EQ(&copy.at(7), &t.at(7)) << "a copy shares the entry, it does not copy it";

  t.insert_or_assign(7, "changed");
  t.erase(8);
  t.insert_or_assign(4 * kC + 1, "new");
  t.erase(3 * kC + 5);
  EXPECT_TRUE(t.modify(9, [](std::string& v) { v += "!"; }));
  EXPECT_FALSE(t.modify(8, [](std::string& v) { v = "gone"; }));

  EXPECT_EQ(copy.size(), 4 * kC);
  EXPECT_EQ(copy.at(7), "7");
  EXPECT_EQ(copy.at(8), "8");
  EXPECT_EQ(copy.at(9), "9");
  EXPECT_EQ(copy.at(3 * kC + 5), std::to_string(3 * kC + 5));
  EXPECT_EQ(copy.get(4 * kC + 1), nullptr);
  EXPECT_EQ(t.at(7), "changed");
  EXPECT_EQ(t.at(9), "9!");
  EXPECT_EQ(t.get(8), nullptr);
  EXPECT_EQ(t.size(), 4 * kC - 1);  // two erased, one added
  // Entries in chunks nobody wrote, and untouched entries of written chunks, are still shared.
  EXPECT_EQ(&copy.at(2 * kC), &t.at(2 * kC));
  EXPECT_EQ(&copy.at(10), &t.at(10));

  // A copy of the copy, then writes to the copy made from: the original copy is unaffected too.
  Table second = copy;
  second.modify_all([](std::string& v) { v = "x"; });
  EXPECT_EQ(copy.at(0), "0");
  EXPECT_EQ(second.at(0), "x");
  EXPECT_EQ(second.size(), copy.size());
}

TEST(SharedTable, AssignmentAlsoShares) {
  Table a, b;
  a.insert_or_assign(1, "one");
  b = a;
  a.insert_or_assign(1, "uno");
  EXPECT_EQ(b.at(1), "one");
  EXPECT_EQ(a.at(1), "uno");
  Table moved = std::move(b);
  EXPECT_EQ(moved.at(1), "one");
}

}  // namespace
}  // namespace qdslam
