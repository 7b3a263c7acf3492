// One step of PIBT (baselines/pibt.py, PIBTCore.step and ConstrainedPIBT.generate): priority
// inheritance with backtracking and LaCAM*'s swap, ported line for line; and the per-node
// arithmetic of LaCAM (baselines/lacam.py). The seeded draws (the tie-breakers) stay in
// Python, so both implementations consume the same random stream.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numeric>
#include <stdexcept>
#include <tuple>
#include <vector>

#include "core.hpp"
#include "intmap.hpp"

namespace mapfcore {

namespace {

// A grid's neighbour lists (Grid.neighbor_lists) and per-cell scratch for the steps.
class PIBTGraph {
 public:
  explicit PIBTGraph(const std::vector<std::vector<int32_t>>& nbrs)
      : occ_now_(nbrs.size(), -1), occ_next_(nbrs.size(), -1), blocked_(nbrs.size(), 0) {
    offsets_.reserve(nbrs.size() + 1);
    offsets_.push_back(0);
    for (const auto& m : nbrs) {
      succ_.insert(succ_.end(), m.begin(), m.end());
      offsets_.push_back(static_cast<int32_t>(succ_.size()));
    }
  }

  // PIBT from cur for the agents in order (see PIBTCore.step); nxt holds -1 or a fixed next
  // cell (already in occ_next). Returns false if stop_on_failure and an agent of order fails.
  bool run(const std::vector<int32_t>& cur, const std::vector<int32_t>& order,
           std::vector<int32_t>& nxt, const int64_t* dist, int64_t cells, const double* tie,
           const std::vector<int32_t>& goals, bool swap, bool stop_on_failure) {
    cur_ = cur.data();
    nxt_ = nxt.data();
    dist_ = dist;
    cells_ = cells;
    tie_ = tie;
    goals_ = goals.data();
    swap_ = swap;
    for (const int32_t i : order) {
      if (nxt[i] < 0 && !pibt(i) && stop_on_failure) return false;
    }
    return true;
  }

  int32_t cells() const { return static_cast<int32_t>(occ_now_.size()); }

  // cells as a tuple of one shared int object per cell id (a LaCAM configuration: a
  // million of them must not hold a million ints each)
  py::tuple config_of(const std::vector<int32_t>& cells) {
    if (ints_.empty()) {
      ints_.reserve(occ_now_.size());
      for (std::size_t c = 0; c < occ_now_.size(); ++c) ints_.push_back(py::int_(c));
    }
    py::tuple out(cells.size());
    for (std::size_t k = 0; k < cells.size(); ++k) {
      out[k] = ints_[static_cast<std::size_t>(cells[k])];
    }
    return out;
  }

  std::vector<int32_t> offsets_;
  std::vector<int32_t> succ_;
  std::vector<int32_t> occ_now_;   // cell -> agent there now, -1: none
  std::vector<int32_t> occ_next_;  // cell -> agent there next, -1: none
  std::vector<uint8_t> blocked_;
  std::vector<int32_t> touched_;   // cells set in the three, to clear after the step
  int64_t inherits = 0;
  int64_t backtracks = 0;
  int64_t swaps = 0;
  int64_t steps = 0;  // pibt_generate calls whose constraints did not collide

 private:
  int32_t degree(int32_t v) const { return offsets_[v + 1] - offsets_[v]; }
  int64_t d(int32_t agent, int32_t v) const {
    return dist_[static_cast<int64_t>(agent) * cells_ + v];
  }

  bool pibt(int32_t i) {
    const int32_t here = cur_[i];
    int32_t cands[8];
    int n = 0;
    cands[n++] = here;
    for (int32_t m = offsets_[here]; m < offsets_[here + 1] && n < 8; ++m) cands[n++] = succ_[m];
    const int64_t* di = dist_ + static_cast<int64_t>(i) * cells_;
    const double* ti = tie_ + static_cast<int64_t>(i) * 5;
    int keys[8];
    std::iota(keys, keys + n, 0);
    std::stable_sort(keys, keys + n, [&](int a, int b) {
      const int64_t da = di[cands[a]];
      const int64_t db = di[cands[b]];
      if (da != db) return da < db;
      return ti[a] < ti[b];
    });
    const int32_t partner = swap_ ? swap_partner(i, here, cands[keys[0]]) : -1;
    if (partner >= 0) std::reverse(keys, keys + n);  // move away from the partner, which follows
    for (int q = 0; q < n; ++q) {
      const int32_t v = cands[keys[q]];
      if (occ_next_[v] >= 0 || blocked_[v]) continue;
      const int32_t j = occ_now_[v];
      if (j >= 0 && j != i && nxt_[j] == here) continue;  // a swap with the one moving in
      nxt_[i] = v;
      mark_next(v, i);
      if (j >= 0 && j != i && nxt_[j] < 0) {
        ++inherits;
        if (!pibt(j)) {
          ++backtracks;  // j stays in v (it took v back): try the next cell
          continue;
        }
      }
      if (q == 0 && partner >= 0 && nxt_[partner] < 0 && occ_next_[here] < 0) {
        nxt_[partner] = here;  // pulled into the cell this agent leaves
        mark_next(here, partner);
        ++swaps;
      }
      return true;
    }
    nxt_[i] = here;
    mark_next(here, i);
    return false;
  }

  // PIBTCore._swap_partner.
  int32_t swap_partner(int32_t i, int32_t here, int32_t best) const {
    if (best == here) return -1;
    const int32_t j = occ_now_[best];
    if (j >= 0 && nxt_[j] < 0 && must_swap(i, j, here, best) && can_swap(best, here)) return j;
    for (int32_t m = offsets_[here]; m < offsets_[here + 1]; ++m) {
      const int32_t u = succ_[m];
      const int32_t k = occ_now_[u];
      if (k < 0 || u == best) continue;
      if (must_swap(k, i, here, best) && can_swap(best, here)) return k;
    }
    return -1;
  }

  // PIBTCore._ways_on: the count and the last one (-1: none).
  std::pair<int, int32_t> ways_on(int32_t v, int32_t back) const {
    int count = 0;
    int32_t last = -1;
    for (int32_t m = offsets_[v]; m < offsets_[v + 1]; ++m) {
      const int32_t u = succ_[m];
      if (u == back) continue;
      const int32_t a = occ_now_[u];
      if (degree(u) == 1 && a >= 0 && goals_[a] == u) continue;
      ++count;
      last = u;
    }
    return {count, last};
  }

  // PIBTCore._must_swap.
  bool must_swap(int32_t pusher, int32_t puller, int32_t at_pusher, int32_t at_puller) const {
    int32_t vp = at_pusher;
    int32_t vq = at_puller;
    while (d(pusher, vq) < d(pusher, vp)) {
      const auto [count, ahead] = ways_on(vq, vp);
      if (count >= 2) return false;  // the puller can step aside there
      if (count == 0) break;         // a dead end
      vp = vq;
      vq = ahead;
    }
    return d(puller, vp) < d(puller, vq) && (d(pusher, vp) == 0 || d(pusher, vq) < d(pusher, vp));
  }

  // PIBTCore._can_swap.
  bool can_swap(int32_t at_pusher, int32_t at_puller) const {
    int32_t vp = at_pusher;
    int32_t vq = at_puller;
    while (vq != at_pusher) {
      const auto [count, ahead] = ways_on(vq, vp);
      if (count >= 2) return true;
      if (count == 0) return false;
      vp = vq;
      vq = ahead;
    }
    return false;
  }

  void mark_next(int32_t v, int32_t i) {
    occ_next_[v] = i;
    touched_.push_back(v);
  }

  const int32_t* cur_ = nullptr;
  int32_t* nxt_ = nullptr;
  const int64_t* dist_ = nullptr;
  int64_t cells_ = 0;
  const double* tie_ = nullptr;
  const int32_t* goals_ = nullptr;
  bool swap_ = false;
  std::vector<py::object> ints_;
};

using Dist = py::array_t<int64_t, py::array::c_style>;
using Tie = py::array_t<double, py::array::c_style>;
using Order = py::array_t<int32_t, py::array::c_style | py::array::forcecast>;
using Priority = py::array_t<double, py::array::c_style | py::array::forcecast>;

// The agents in decreasing priority, ties by index (Python's stable sort on -priority).
std::vector<int32_t> by_priority(const double* priority, const std::vector<int32_t>& agents) {
  std::vector<int32_t> order(agents);
  std::stable_sort(order.begin(), order.end(),
                   [priority](int32_t a, int32_t b) { return -priority[a] < -priority[b]; });
  return order;
}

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

// The step's setup and cleanup around PIBTGraph::run, on checked inputs: dist (agents,
// cells) and tie (agents, 5) as row-major pointers.
// agents: those that take part, ascending (the Python dict of the cells held now is built
// in that order), order: the same by priority.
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

// ConstrainedPIBT.generate: None when the fixed cells collide (two on one cell, or two
// constrained agents swapping) or an agent is left without a cell.
py::object generate(PIBTGraph& g, const Dist& dist, const std::vector<int32_t>& cur,
                    const Order& ranked, const std::vector<int32_t>& goals,
                    const std::vector<int32_t>& who, const std::vector<int32_t>& where,
                    const Tie& tie, bool swap) {
  const auto n = static_cast<int64_t>(cur.size());
  if (who.size() != where.size()) throw std::invalid_argument("pibt: who and where differ");
  check_ids(g, cur, who, n);
  check_ids(g, where, {}, n);
  std::vector<int32_t> nxt(cur.size(), -1);
  bool collide = false;
  for (std::size_t k = 0; k < who.size() && !collide; ++k) {
    if (g.occ_next_[where[k]] >= 0) collide = true;  // two constrained agents on one cell
    nxt[who[k]] = where[k];
    g.occ_next_[where[k]] = who[k];
  }
  for (std::size_t k = 0; k < who.size(); ++k) g.occ_next_[where[k]] = -1;
  if (collide) return py::none();
  for (int64_t i = 0; i < n; ++i) g.occ_now_[cur[i]] = static_cast<int32_t>(i);
  for (std::size_t k = 0; k < who.size() && !collide; ++k) {
    const int32_t j = g.occ_now_[where[k]];
    collide = j >= 0 && j != who[k] && nxt[j] == cur[who[k]];  // a constrained swap
  }
  for (int64_t i = 0; i < n; ++i) g.occ_now_[cur[i]] = -1;
  if (collide) return py::none();
  ++g.steps;
  std::vector<int32_t> all(cur.size());
  std::iota(all.begin(), all.end(), 0);
  const std::vector<int32_t> order = order_of(ranked);
  if (assign(g, dist, cur, all, order, nxt, py::set(), tie, goals, swap, true).is_none()) {
    return py::none();
  }
  return g.config_of(nxt);
}

// The values of a tuple of ints (a LaCAM configuration).
class Ints {
 public:
  explicit Ints(const py::handle& seq)
      : seq_(PySequence_Fast(seq.ptr(), "a configuration is a sequence of cell ids")) {
    if (seq_ == nullptr) throw py::error_already_set();
  }
  ~Ints() { Py_DECREF(seq_); }
  Ints(const Ints&) = delete;
  Ints& operator=(const Ints&) = delete;
  Py_ssize_t size() const { return PySequence_Fast_GET_SIZE(seq_); }
  long operator[](Py_ssize_t i) const {
    const long v = PyLong_AsLong(PySequence_Fast_GET_ITEM(seq_, i));
    if (v == -1 && PyErr_Occurred()) throw py::error_already_set();
    return v;
  }

 private:
  PyObject* seq_;
};

// LaCAM's edge cost: the agents not resting on their goals in both a and b.
int64_t config_loss(const py::handle& a, const py::handle& b, const py::handle& goals) {
  const Ints x(a);
  const Ints y(b);
  const Ints g(goals);
  if (x.size() != g.size() || y.size() != g.size()) {
    throw std::invalid_argument("config_loss: configurations of different sizes");
  }
  int64_t out = 0;
  for (Py_ssize_t i = 0; i < g.size(); ++i) {
    const long gi = g[i];
    out += !(x[i] == gi && y[i] == gi);
  }
  return out;
}

// The child computation of LaCAM.plan: the edge's loss, h, the priorities and the order.
py::tuple lacam_child(const Dist& dist, const std::vector<int32_t>& goals,
                      const std::vector<int32_t>& parent, const Priority& before,
                      const std::vector<int32_t>& config) {
  const auto n = static_cast<int64_t>(goals.size());
  if (dist.ndim() != 2 || dist.shape(0) != n || static_cast<int64_t>(parent.size()) != n ||
      before.ndim() != 1 || before.shape(0) != n || static_cast<int64_t>(config.size()) != n) {
    throw std::invalid_argument("lacam_child: one value per agent and dist (agents, cells)");
  }
  const int64_t cells = dist.shape(1);
  const int64_t* d = dist.data();
  py::array_t<double> priority(n);
  double* p = priority.mutable_data();
  const double* q = before.data();
  int64_t loss = 0;
  int64_t h = 0;
  for (int64_t i = 0; i < n; ++i) {
    const int32_t c = config[i];
    if (c < 0 || c >= cells) throw std::invalid_argument("lacam_child: a cell out of range");
    loss += !(parent[i] == goals[i] && c == goals[i]);
    h += d[i * cells + c];
    p[i] = c == goals[i] ? q[i] - std::floor(q[i]) : q[i] + 1.0;
  }
  std::vector<int32_t> all(static_cast<std::size_t>(n));
  std::iota(all.begin(), all.end(), 0);
  const std::vector<int32_t> order = by_priority(p, all);
  py::array_t<int32_t> out(n);
  std::copy(order.begin(), order.end(), out.mutable_data());
  return py::make_tuple(loss, h, priority, out);
}

}  // namespace

void bind_pibt(py::module_& m) {
  m.def("config_loss", &config_loss, py::arg("a"), py::arg("b"), py::arg("goals"),
        "The loss of baselines.lacam.LaCAM.plan (see there).");
  m.def("lacam_child", &lacam_child, "The child of a node in baselines.lacam.LaCAM.plan.");
  py::class_<PIBTGraph>(m, "PIBTGraph")
      .def(py::init<const std::vector<std::vector<int32_t>>&>(), py::arg("nbrs"))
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
