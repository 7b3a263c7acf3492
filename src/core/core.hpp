// The shared pieces of baselines._core: one problem's successors and distance maps, the
// mirror of a ConflictTable's indices as counts, and the conversion of Python int sets.
#pragma once

#include <pybind11/pybind11.h>

#include <cstddef>
#include <cstdint>
#include <utility>
#include <vector>

#include "intmap.hpp"

namespace mapfcore {

namespace py = pybind11;

// The static part of one problem: CSR successors (free neighbours, then the cell itself) and
// the distance maps of the agents planned so far.
class SearchEnv {
 public:
  SearchEnv(const std::vector<std::vector<int>>& moves, int cells, int agents)
      : cells_(cells), h_(static_cast<std::size_t>(agents)) {
    offsets_.reserve(moves.size() + 1);
    offsets_.push_back(0);
    for (const auto& m : moves) {
      succ_.insert(succ_.end(), m.begin(), m.end());
      offsets_.push_back(static_cast<int>(succ_.size()));
    }
  }

  // The same successors from Grid.neighbor_table: table[c * 4 + a] is the cell that move a
  // reaches from c, or -1 (Env.moves lists those in action order, then c itself).
  SearchEnv(const int64_t* table, int cells, int agents)
      : cells_(cells), h_(static_cast<std::size_t>(agents)) {
    offsets_.reserve(static_cast<std::size_t>(cells) + 1);
    succ_.reserve(static_cast<std::size_t>(cells) * 5);
    offsets_.push_back(0);
    for (int c = 0; c < cells; ++c) {
      for (int a = 0; a < 4; ++a) {
        const int64_t n = table[static_cast<std::size_t>(c) * 4 + a];
        if (n >= 0) succ_.push_back(static_cast<int>(n));
      }
      succ_.push_back(c);
      offsets_.push_back(static_cast<int>(succ_.size()));
    }
  }

  bool has_h(int agent) const { return !h_.at(static_cast<std::size_t>(agent)).empty(); }
  void set_h(int agent, std::vector<int32_t> h) {
    h_.at(static_cast<std::size_t>(agent)) = std::move(h);
  }

  int cells_;
  std::vector<int> offsets_;
  std::vector<int> succ_;
  std::vector<std::vector<int32_t>> h_;
};

// f(false, t * N + c) for every step of path and f(true, (t * N + u) * N + v) for every move
// u -> v arriving at t (conflicts._path_keys).
template <class F>
void for_path_keys(const std::vector<int32_t>& path, int64_t N, F f) {
  int64_t prev = -1;
  for (std::size_t t = 0; t < path.size(); ++t) {
    const int64_t c = path[t];
    const auto tt = static_cast<int64_t>(t);
    f(false, tt * N + c);
    if (t && c != prev) f(true, (tt * N + prev) * N + c);
    prev = c;
  }
}

// A mirror of a ConflictTable's indices as counts: V[t * N + c] and E[(t * N + u) * N + v] are
// the numbers of agents there (the bit counts of the Python masks); rest[c] = T + 1 for the
// agent resting at c after T (0: none). add/remove take the path itself and derive its keys
// as conflicts._path_keys does.
class CountTable {
 public:
  explicit CountTable(int64_t cells) : cells_(cells) {}

  void add(const py::handle& path) { update(path, 1); }
  void remove(const py::handle& path) { update(path, -1); }
  void set_rest(int64_t cell, int64_t t) { rest[cell] = t + 1; }
  void del_rest(int64_t cell) { rest[cell] = 0; }

  // The same, for a path already read into cells.
  void update(const std::vector<int32_t>& path, int64_t delta) {
    for_path_keys(path, cells_, [&](bool move, int64_t key) { (move ? E : V)[key] += delta; });
  }

  IntMap V{1024};
  IntMap E{1024};
  IntMap rest{64};

 private:
  void update(const py::handle& path, int64_t delta);

  int64_t cells_;
};

// The cells of a Python sequence of ints.
std::vector<int32_t> cells_of(const py::handle& path);

// A Python iterable of ints as a set (values 1).
IntMap set_of(const py::handle& items);

// A Constraints.rest dict (cell -> first blocked time) as a map; empty for None.
IntMap rest_of(const py::object& rest);

void bind_mdd(py::module_& m);
void bind_conflicts(py::module_& m);
void bind_pibt(py::module_& m);
void bind_cover(py::module_& m);
void bind_classify(py::module_& m);
void bind_distances(py::module_& m);
void bind_reservations(py::module_& m);
void bind_lacam(py::module_& m);

}  // namespace mapfcore
