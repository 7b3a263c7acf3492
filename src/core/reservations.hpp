// HCA*'s reservation table (baselines.hca.Reservations) kept in the core across agents, and
// read-only views of its maps that a search reads in place of converted Python sets.
#pragma once

#include <pybind11/pybind11.h>

#include <cstdint>

#include "intmap.hpp"

namespace mapfcore {

namespace py = pybind11;

// The state of baselines.hca.Reservations: reserved states t * N + c, the reverse of every
// reserved move (t * N + v) * N + u (so a later agent cannot swap with it), rest (goal ->
// the time from which its agent holds it for ever), max_t and each cell's last reserved time
// (visits, stored as t + 1). It grows with every agent planned; holding it here spares each
// search converting it from Python.
class Reservations {
 public:
  explicit Reservations(int64_t cells) : cells_(cells) {}

  // Reservations.reserve: the cells of path from time t0; with rest, its last cell for ever.
  void reserve(const py::handle& path, int64_t t0, bool rest_there);

  int64_t last(int64_t cell) const { return visits.get(cell, 0) - 1; }  // -1: never
  int64_t rest_max() const;

  IntMap vertex{1024};
  IntMap edge{1024};
  IntMap rest{16};
  IntMap visits{256};
  int64_t max_t = -1;

 private:
  int64_t cells_;
};

// One of a Reservations' maps as Python sees it: a set of keys (vertex, edge) or a mapping
// (rest); the table must outlive it (the bindings keep it alive).
struct MapView {
  const IntMap* map;
};

// A Constraints' vertex or edge set: the map behind a MapView, or the Python set converted
// into storage.
const IntMap& read_set(const py::handle& items, IntMap& storage);

// A Constraints' rest: the map behind a MapView, the dict converted into storage, or null
// for None.
const IntMap* read_rest(const py::object& rest, IntMap& storage);

}  // namespace mapfcore
