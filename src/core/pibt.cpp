// One step of PIBT (baselines/pibt.py, PIBTCore.step and ConstrainedPIBT.generate): priority
// inheritance with backtracking and LaCAM*'s swap, ported line for line (LaCAM's search, which
// calls the generator, is in lacam.cpp). The seeded draws (the tie-breakers) stay in
// Python, so both implementations consume the same random stream.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numeric>
#include <stdexcept>
#include <vector>

#include "core.hpp"
#include "pibt.hpp"

namespace mapfcore {

namespace {

using Dist = py::array_t<int64_t, py::array::c_style>;
using Tie = py::array_t<double, py::array::c_style>;
using Order = py::array_t<int32_t, py::array::c_style | py::array::forcecast>;

}  // namespace

std::vector<int32_t> by_priority(const double* priority, const std::vector<int32_t>& agents) {
  std::vector<int32_t> order(agents);
  std::stable_sort(order.begin(), order.end(),
                   [priority](int32_t a, int32_t b) { return -priority[a] < -priority[b]; });
  return order;
}

namespace {

// The shapes of the distance maps (agents, cells) for n agents on g's cells.
void check_dist(const PIBTGraph& g, const Dist& dist, int64_t n) {
  if (dist.ndim() != 2 || dist.shape(0) != n || dist.shape(1) != g.cells()) {
    throw std::invalid_argument("pibt: dist (agents, cells) expected");
  }
}

// Agents and cells in range: ids below n, cells below g's.
void check_ids(const PIBTGraph& g, const std::vector<int32_t>& cells,
               const std::vector<int32_t>& agents, int64_t n) {
  for (const int32_t c : cells) {
    if (c < 0 || c >= g.cells()) throw std::invalid_argument("pibt: a cell out of range");
  }
  for (const int32_t i : agents) {
    if (i < 0 || i >= n) throw std::invalid_argument("pibt: an agent out of range");
  }
}

}  // namespace

bool assign_checked(PIBTGraph& g, const int64_t* dist, const std::vector<int32_t>& cur,
                    const std::vector<int32_t>& agents, const std::vector<int32_t>& order,
                    std::vector<int32_t>& nxt, const std::vector<int32_t>& blocked,
                    const double* tie, const std::vector<int32_t>& goals, bool swap,
                    bool stop_on_failure) {
  auto& touched = g.touched_;
  touched.clear();
  for (const int32_t c : blocked) {
    g.blocked_.at(static_cast<std::size_t>(c)) = 1;
    touched.push_back(c);
  }
  for (const int32_t i : agents) {
    g.occ_now_[cur[i]] = i;  // later agents overwrite, as the Python dict does
    touched.push_back(cur[i]);
  }
  const auto n = static_cast<int64_t>(cur.size());
  for (int64_t i = 0; i < n; ++i) {
    if (nxt[i] >= 0) {
      g.occ_next_[nxt[i]] = static_cast<int32_t>(i);
      touched.push_back(nxt[i]);
    }
  }
  const bool ok = g.run(cur, order, nxt, dist, g.cells(), tie, goals, swap, stop_on_failure);
  for (const int32_t c : touched) {
    g.occ_now_[c] = -1;
    g.occ_next_[c] = -1;
    g.blocked_[c] = 0;
  }
  touched.clear();
  return ok;
}

namespace {

// assign_checked from Python values: nxt, or None if stop_on_failure and an agent failed.
py::object assign(PIBTGraph& g, const Dist& dist, const std::vector<int32_t>& cur,
                  const std::vector<int32_t>& agents, const std::vector<int32_t>& order,
                  std::vector<int32_t>& nxt, const py::handle& blocked, const Tie& tie,
                  const std::vector<int32_t>& goals, bool swap, bool stop_on_failure) {
  const auto n = static_cast<int64_t>(cur.size());
  check_dist(g, dist, n);
  if (tie.ndim() != 2 || tie.shape(0) != n || tie.shape(1) != 5 ||
      static_cast<int64_t>(goals.size()) != n || static_cast<int64_t>(nxt.size()) != n) {
    throw std::invalid_argument("pibt: tie (agents, 5) and a goal per agent expected");
  }
  check_ids(g, cur, order, n);
  check_ids(g, goals, {}, n);
  std::vector<int32_t> cells;
  for (auto item : blocked) cells.push_back(item.cast<int32_t>());
  check_ids(g, cells, {}, n);
  if (!assign_checked(g, dist.data(), cur, agents, order, nxt, cells, tie.data(), goals, swap,
                      stop_on_failure)) {
    return py::none();
  }
  return py::cast(nxt);
}

// One step of PIBTCore.step on checked inputs: every active agent's next cell (inactive
// agents keep theirs); the priorities p updated in place.
std::vector<int32_t> step_checked(PIBTGraph& g, const int64_t* dist,
                                  const std::vector<int32_t>& cur,
                                  const std::vector<bool>& active, double* p,
                                  const std::vector<int32_t>& goals,
                                  const std::vector<int32_t>& blocked, const double* tie,
                                  bool swap) {
  const auto n = static_cast<int32_t>(cur.size());
  std::vector<int32_t> agents;
  for (int32_t i = 0; i < n; ++i) {
    if (active[i]) agents.push_back(i);
  }
  const std::vector<int32_t> order = by_priority(p, agents);
  std::vector<int32_t> nxt(cur.size(), -1);
  assign_checked(g, dist, cur, agents, order, nxt, blocked, tie, goals, swap, false);
  for (const int32_t i : order) {
    if (nxt[i] == goals[i]) {
      p[i] -= std::floor(p[i]);
    } else {
      p[i] += 1.0;
    }
  }
  for (int32_t i = 0; i < n; ++i) {
    if (!active[i]) nxt[i] = cur[i];
  }
  return nxt;
}

// Shapes and ranges of a step's inputs (PIBTCore.step and .rollout).
void check_step(const PIBTGraph& g, const Dist& dist, const std::vector<int32_t>& cur,
                const std::vector<bool>& active, const py::array_t<double, py::array::c_style>& p,
                const std::vector<int32_t>& goals) {
  const auto n = static_cast<int64_t>(cur.size());
  if (static_cast<int64_t>(active.size()) != n || p.ndim() != 1 || p.shape(0) != n ||
      static_cast<int64_t>(goals.size()) != n) {
    throw std::invalid_argument("pibt_step: one flag, one priority and one goal per agent");
  }
  check_dist(g, dist, n);
  check_ids(g, cur, {}, n);
  check_ids(g, goals, {}, n);
}

// An order (agent ids) as a vector.
std::vector<int32_t> order_of(const Order& order) {
  if (order.ndim() != 1) throw std::invalid_argument("pibt: order is one agent id after another");
  return {order.data(), order.data() + order.shape(0)};
}

// ConstrainedPIBT.generate: None when the fixed cells collide or an agent is left without
// a cell (see generate_checked).
py::object generate(PIBTGraph& g, const Dist& dist, const std::vector<int32_t>& cur,
                    const Order& ranked, const std::vector<int32_t>& goals,
                    const std::vector<int32_t>& who, const std::vector<int32_t>& where,
                    const Tie& tie, bool swap) {
  const auto n = static_cast<int64_t>(cur.size());
  if (who.size() != where.size()) throw std::invalid_argument("pibt: who and where differ");
  check_ids(g, cur, who, n);
  check_ids(g, where, {}, n);
  check_dist(g, dist, n);
  if (tie.ndim() != 2 || tie.shape(0) != n || tie.shape(1) != 5 ||
      static_cast<int64_t>(goals.size()) != n) {
    throw std::invalid_argument("pibt: tie (agents, 5) and a goal per agent expected");
  }
  const std::vector<int32_t> order = order_of(ranked);
  check_ids(g, goals, order, n);
  std::vector<int32_t> nxt(cur.size(), -1);
  if (!generate_checked(g, dist.data(), cur, order, goals, who, where, tie.data(), swap, nxt)) {
    return py::none();
  }
  return g.config_of(nxt);
}

}  // namespace

bool generate_checked(PIBTGraph& g, const int64_t* dist, const std::vector<int32_t>& cur,
                      const std::vector<int32_t>& order, const std::vector<int32_t>& goals,
                      const std::vector<int32_t>& who, const std::vector<int32_t>& where,
                      const double* tie, bool swap, std::vector<int32_t>& nxt) {
  const auto n = static_cast<int64_t>(cur.size());
  bool collide = false;
  for (std::size_t k = 0; k < who.size() && !collide; ++k) {
    if (g.occ_next_[where[k]] >= 0) collide = true;  // two constrained agents on one cell
    nxt[who[k]] = where[k];
    g.occ_next_[where[k]] = who[k];
  }
  for (std::size_t k = 0; k < who.size(); ++k) g.occ_next_[where[k]] = -1;
  if (collide) return false;
  for (int64_t i = 0; i < n; ++i) g.occ_now_[cur[i]] = static_cast<int32_t>(i);
  for (std::size_t k = 0; k < who.size() && !collide; ++k) {
    const int32_t j = g.occ_now_[where[k]];
    collide = j >= 0 && j != who[k] && nxt[j] == cur[who[k]];  // a constrained swap
  }
  for (int64_t i = 0; i < n; ++i) g.occ_now_[cur[i]] = -1;
  if (collide) return false;
  ++g.steps;
  std::vector<int32_t> all(cur.size());
  std::iota(all.begin(), all.end(), 0);
  return assign_checked(g, dist, cur, all, order, nxt, {}, tie, goals, swap, true);
}

namespace {

}  // namespace

void bind_pibt(py::module_& m) {
  py::class_<PIBTGraph>(m, "PIBTGraph")
      .def(py::init<const std::vector<std::vector<int32_t>>&>(), py::arg("nbrs"))
      .def_static(
          "from_table",
          [](const py::array_t<int64_t, py::array::c_style | py::array::forcecast>& table) {
            if (table.ndim() != 2 || table.shape(1) != 4) {
              throw std::invalid_argument("PIBTGraph.from_table: a (cells, 4) table expected");
            }
            return PIBTGraph(table.data(), static_cast<std::size_t>(table.shape(0)));
          },
          py::arg("table"))
      .def_readwrite("inherits", &PIBTGraph::inherits)
      .def_readwrite("backtracks", &PIBTGraph::backtracks)
      .def_readwrite("swaps", &PIBTGraph::swaps)
      .def_readwrite("steps", &PIBTGraph::steps);
  m.def(
      "pibt_step",
      [](PIBTGraph& g, const Dist& dist, const std::vector<int32_t>& cur,
         const std::vector<bool>& active, py::array_t<double, py::array::c_style> priority,
         const std::vector<int32_t>& goals, const py::handle& blocked, const Tie& tie,
         bool swap) {
        check_step(g, dist, cur, active, priority, goals);
        const auto n = static_cast<int64_t>(cur.size());
        if (tie.ndim() != 2 || tie.shape(0) != n || tie.shape(1) != 5) {
          throw std::invalid_argument("pibt_step: tie (agents, 5) expected");
        }
        std::vector<int32_t> cells;
        for (auto item : blocked) cells.push_back(item.cast<int32_t>());
        check_ids(g, cells, {}, n);
        return step_checked(g, dist.data(), cur, active, priority.mutable_data(), goals, cells,
                            tie.data(), swap);
      },
      "PIBTCore.step (see there).");
  m.def(
      "pibt_rollout",
      [](PIBTGraph& g, const Dist& dist, std::vector<int32_t> cur, std::vector<bool> active,
         py::array_t<double, py::array::c_style> priority, const std::vector<int32_t>& goals,
         const Tie& ties, bool swap, bool disappear) {
        // PIBTCore.rollout's loop for ties.shape[0] steps at most: (steps, visits, cur,
        // active), visits[t, i] the cell agent i moved to at step t, -1 if it had left
        check_step(g, dist, cur, active, priority, goals);
        const auto n = static_cast<int64_t>(cur.size());
        if (ties.ndim() != 3 || ties.shape(1) != n || ties.shape(2) != 5) {
          throw std::invalid_argument("pibt_rollout: ties (steps, agents, 5) expected");
        }
        const int64_t most = ties.shape(0);
        py::array_t<int32_t> visits({most, n});
        int32_t* out = visits.mutable_data();
        double* p = priority.mutable_data();
        const std::vector<int32_t> none;
        int64_t steps = 0;
        for (; steps < most; ++steps) {
          bool moving = false;
          for (int64_t i = 0; i < n && !moving; ++i) moving = active[i] && cur[i] != goals[i];
          if (!moving) break;
          cur = step_checked(g, dist.data(), cur, active, p, goals, none,
                             ties.data() + steps * n * 5, swap);
          int32_t* row = out + steps * n;
          for (int64_t i = 0; i < n; ++i) {
            row[i] = active[i] ? cur[i] : -1;
            if (active[i] && disappear && cur[i] == goals[i]) active[i] = false;
          }
        }
        return py::make_tuple(steps, visits, cur, active);
      },
      "The loop of PIBTCore.rollout (see there).");
  m.def("pibt_generate", &generate, "ConstrainedPIBT.generate (see there).");
}

}  // namespace mapfcore
