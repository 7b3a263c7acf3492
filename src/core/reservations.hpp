// HCA*'s reservation table (baselines.hca.Reservations) kept in the core across agents, and
// read-only views of its maps that a search reads in place of converted Python sets.
#pragma once

#include <pybind11/pybind11.h>

#include <cstdint>
#include <vector>

#include "core.hpp"
#include "intmap.hpp"

namespace mapfcore {

namespace py = pybind11;

// The state of baselines.hca.Reservations: reserved states t * N + c, the reverse of every
// reserved move (t * N + v) * N + u (so a later agent cannot swap with it), rest (goal ->
// the time from which its agent holds it for ever), max_t and each cell's last reserved time
// (visits, stored as t + 1). It grows with every agent planned; holding it here spares each
// search converting it from Python.
//
// vertex and edge are also kept dense, a byte per (t, c) for t_lo <= t <= max_t, because
// the search looks them up for every successor and the hash probes were a third of its
// time: kHeld when c is reserved at t, bit j when the move into c from its j-th successor in
// env arriving at t is reserved (edge holds its reverse). A path that starts before t_lo
// drops them for good, as does a cell of more than 7 successors: the maps answer.
class Reservations {
 public:
  static constexpr uint8_t kHeld = 0x80;

  explicit Reservations(const SearchEnv& env);

  // Reservations.reserve: the cells of path from time t0; with rest, its last cell for ever.
  void reserve(const py::handle& path, int64_t t0, bool rest_there);

  int64_t last(int64_t cell) const { return visits.get(cell, 0) - 1; }  // -1: never
  int64_t rest_max() const;

  // The dense bytes of time t (cell c at [c]), or null: none kept for t.
  const uint8_t* row(int64_t t) const {
    if (!dense_ok_ || t < t_lo_ || t > max_t) return nullptr;
    return dense_.data() + (t - t_lo_) * cells_;
  }
  const SearchEnv* env() const { return env_; }

  IntMap vertex{1024};
  IntMap edge{1024};
  IntMap rest{16};
  IntMap visits{256};
  int64_t max_t = -1;

 private:
  void densify(const std::vector<int32_t>& cells, int64_t t0);
  void drop_dense();

  const SearchEnv* env_;
  int64_t cells_;
  bool dense_ok_ = true;
  int64_t t_lo_ = -1;  // the first reserved path's start
  std::vector<uint8_t> dense_;
};

// One of a Reservations' maps as Python sees it: a set of keys (vertex, edge) or a mapping
// (rest); the table must outlive it (the bindings keep it alive).
struct MapView {
  const IntMap* map;
  const Reservations* table;
};

// The table whose dense bytes may answer a search's vertex and edge checks: both are views of
// its maps and it indexes env's successors; else null.
const Reservations* dense_table(const py::handle& vertex, const py::handle& edge,
                                const SearchEnv& env);

// A Constraints' vertex or edge set: the map behind a MapView, or the Python set converted
// into storage.
const IntMap& read_set(const py::handle& items, IntMap& storage);

// A Constraints' rest: the map behind a MapView, the dict converted into storage, or null
// for None.
const IntMap* read_rest(const py::object& rest, IntMap& storage);

}  // namespace mapfcore
