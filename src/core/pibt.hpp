// PIBT's step machinery shared by the PIBT bindings (pibt.cpp) and LaCAM's compiled search
// (lacam.cpp): the grid's graph with its scratch, and the step and generator on checked inputs.
#pragma once

#include <pybind11/pybind11.h>

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <numeric>
#include <utility>
#include <vector>

#include "core.hpp"

namespace mapfcore {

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

  // The same graph from Grid.neighbor_table: table[c * 4 + a] is the cell move a reaches
  // from c, or -1 (Grid.neighbor_lists keeps the others in action order).
  PIBTGraph(const int64_t* table, std::size_t cells)
      : occ_now_(cells, -1), occ_next_(cells, -1), blocked_(cells, 0) {
    offsets_.reserve(cells + 1);
    succ_.reserve(cells * 4);
    offsets_.push_back(0);
    for (std::size_t c = 0; c < cells; ++c) {
      for (std::size_t a = 0; a < 4; ++a) {
        const int64_t n = table[c * 4 + a];
        if (n >= 0) succ_.push_back(static_cast<int32_t>(n));
      }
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

// The agents in decreasing priority, ties by index (Python's stable sort on -priority).
std::vector<int32_t> by_priority(const double* priority, const std::vector<int32_t>& agents);

// The step's setup and cleanup around PIBTGraph::run, on checked inputs: dist (agents,
// cells) and tie (agents, 5) as row-major pointers.
// agents: those that take part, ascending (the Python dict of the cells held now is built
// in that order), order: the same by priority.
bool assign_checked(PIBTGraph& g, const int64_t* dist, const std::vector<int32_t>& cur,
                    const std::vector<int32_t>& agents, const std::vector<int32_t>& order,
                    std::vector<int32_t>& nxt, const std::vector<int32_t>& blocked,
                    const double* tie, const std::vector<int32_t>& goals, bool swap,
                    bool stop_on_failure);

// ConstrainedPIBT.generate on checked inputs: nxt (cur's size, all -1) filled with the next
// configuration; false when the fixed cells collide (two on one cell, or two constrained
// agents swapping) or an agent is left without a cell.
bool generate_checked(PIBTGraph& g, const int64_t* dist, const std::vector<int32_t>& cur,
                      const std::vector<int32_t>& order, const std::vector<int32_t>& goals,
                      const std::vector<int32_t>& who, const std::vector<int32_t>& where,
                      const double* tie, bool swap, std::vector<int32_t>& nxt);

}  // namespace mapfcore
