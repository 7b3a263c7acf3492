// LaCAM's high-level search (baselines/lacam.py, LaCAM.plan), ported loop for loop: the
// explored table, the depth-first stack, the lazy constraint nodes, LaCAM*'s rewiring and
// pruning. The seeded draws stay in Python (the search calls the numpy Generator in the
// reference's order), so both implementations consume the same random stream.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <deque>
#include <numeric>
#include <optional>
#include <stdexcept>
#include <utility>
#include <vector>

#include "core.hpp"
#include "pibt.hpp"

namespace mapfcore {

namespace {

using namespace pybind11::literals;

using Dist = py::array_t<int64_t, py::array::c_style>;
using Priority = py::array_t<double, py::array::c_style | py::array::forcecast>;
using Draws = py::array_t<int64_t, py::array::c_style | py::array::forcecast>;

// A low-level constraint node: agent who goes to where, on top of its parent's constraints
// (a tree, so a node does not copy its ancestors' as the reference's tuples do); next is
// the one after it in its high-level node's FIFO (-1: the last).
struct Low {
  int32_t parent;
  int32_t who;
  int32_t where;
  int32_t depth;
  int32_t next;
};

// A high-level node (the reference's _High); its configuration, priorities and order are
// rows of the search's pools.
struct High {
  int32_t parent;
  int64_t g;
  int64_t h;
  int32_t head;  // the FIFO of constraint nodes still to expand, -1: empty
  int32_t tail;
  uint64_t hash;
  std::vector<std::pair<int32_t, int64_t>> neighbors;  // successors and the edges' losses
};

class Search {
 public:
  Search(PIBTGraph& graph, const Dist& dist, std::vector<int32_t> goals, const py::object& rng,
         bool star, bool swap)
      : graph_(graph),
        dist_(dist.data()),
        cells_(dist.shape(1)),
        n_(static_cast<int64_t>(goals.size())),
        goals_(std::move(goals)),
        permutation_(rng.attr("permutation")),
        random_(rng.attr("random")),
        star_(star),
        swap_(swap),
        slots_(1024, -1) {}

  // LaCAM.plan's loop from start, the root's priorities p0; clock() is read as the
  // reference reads time.perf_counter(): before every iteration if there is a deadline,
  // and when the first plan is found.
  py::tuple run(const std::vector<int32_t>& start, const double* p0, const py::object& clock,
                std::optional<double> deadline) {
    const int32_t root = add(start.data(), -1, 0, h_of(start.data()), p0);
    insert(root);
    std::vector<int32_t> stack{root};
    int32_t best = -1;
    py::object first_visits = py::none();
    py::object first_at = py::none();
    int64_t low_nodes = 0;
    std::vector<int32_t> cur(n_), nxt(n_), order(n_), who, where;
    py::array_t<double> ties({n_, static_cast<int64_t>(5)});
    for (uint64_t iteration = 1; !stack.empty(); ++iteration) {
      // the loop may run for minutes with no Python bytecode in between: let Ctrl-C in
      if (iteration % 1024 == 0 && PyErr_CheckSignals() != 0) throw py::error_already_set();
      if (deadline && clock().cast<double>() > *deadline) break;
      const int32_t v = stack.back();
      if (best >= 0 && nodes_[v].g + nodes_[v].h >= nodes_[best].g) {
        stack.pop_back();
        continue;
      }
      if (best < 0 && std::equal(goals_.begin(), goals_.end(), config(v))) {
        best = v;
        first_at = clock();
        first_visits = visits(v);
        if (!star_) break;
        continue;
      }
      const int32_t low = nodes_[v].head;
      if (low < 0) {
        stack.pop_back();
        continue;
      }
      nodes_[v].head = lows_[low].next;
      if (nodes_[v].head < 0) nodes_[v].tail = -1;
      const int32_t depth = lows_[low].depth;
      if (depth < n_) {
        const int32_t i = orders_[static_cast<std::size_t>(v) * n_ + depth];
        const int32_t here = config(v)[i];
        std::vector<int32_t> cells{here};
        for (int32_t m = graph_.offsets_[here]; m < graph_.offsets_[here + 1]; ++m) {
          cells.push_back(graph_.succ_[m]);
        }
        const Draws perm(permutation_(cells.size()));
        for (py::ssize_t k = 0; k < perm.shape(0); ++k) {
          const int32_t cell = cells.at(static_cast<std::size_t>(perm.data()[k]));
          append(v, Low{low, i, cell, depth + 1, -1});
          ++low_nodes;
        }
      }
      random_("out"_a = ties);  // the reference's rng.random((n, 5)) of every generate call
      constraints(low, who, where);
      std::copy(config(v), config(v) + n_, cur.begin());
      std::copy(orders_.begin() + v * n_, orders_.begin() + (v + 1) * n_, order.begin());
      std::fill(nxt.begin(), nxt.end(), -1);
      if (!generate_checked(graph_, dist_, cur, order, goals_, who, where, ties.data(), swap_,
                            nxt)) {
        continue;
      }
      const uint64_t hash = hash_of(nxt.data());
      const int32_t known = find(nxt.data(), hash);
      if (known >= 0) {
        // a node whose cost fell may have been pruned: search on from it again
        std::vector<int32_t> again = rewire(v, known, loss(config(v), nxt.data()));
        again.push_back(known);
        for (const int32_t a : again) {
          if (nodes_[a].head >= 0 && (best < 0 || nodes_[a].g + nodes_[a].h < nodes_[best].g)) {
            stack.push_back(a);
          }
        }
        continue;
      }
      const int64_t edge = loss(config(v), nxt.data());
      std::vector<double> p(priorities_.begin() + v * n_, priorities_.begin() + (v + 1) * n_);
      for (int64_t i = 0; i < n_; ++i) {
        p[i] = nxt[i] == goals_[i] ? p[i] - std::floor(p[i]) : p[i] + 1.0;
      }
      const int32_t kid = add(nxt.data(), v, nodes_[v].g + edge, h_of(nxt.data()), p.data());
      nodes_[v].neighbors.emplace_back(kid, edge);
      insert(kid);
      if (best < 0 || nodes_[kid].g + nodes_[kid].h < nodes_[best].g) stack.push_back(kid);
    }
    const py::object final_visits = best >= 0 ? py::object(visits(best)) : py::none();
    const int64_t final_loss = best >= 0 ? nodes_[best].g : 0;
    return py::make_tuple(final_visits, first_visits, first_at, nodes_.size(), low_nodes,
                          stack.empty(), final_loss);
  }

 private:
  const int32_t* config(int32_t v) const {
    return configs_.data() + static_cast<std::size_t>(v) * n_;
  }

  int64_t h_of(const int32_t* c) const {
    int64_t h = 0;
    for (int64_t i = 0; i < n_; ++i) h += dist_[i * cells_ + c[i]];
    return h;
  }

  // LaCAM's edge cost: the agents not resting on their goals in both a and b.
  int64_t loss(const int32_t* a, const int32_t* b) const {
    int64_t out = 0;
    for (int64_t i = 0; i < n_; ++i) out += !(a[i] == goals_[i] && b[i] == goals_[i]);
    return out;
  }

  // A new high-level node with one empty constraint node in its FIFO.
  int32_t add(const int32_t* c, int32_t parent, int64_t g, int64_t h, const double* p) {
    const auto v = static_cast<int32_t>(nodes_.size());
    configs_.insert(configs_.end(), c, c + n_);
    priorities_.insert(priorities_.end(), p, p + n_);
    std::vector<int32_t> all(n_);
    std::iota(all.begin(), all.end(), 0);
    const std::vector<int32_t> order = by_priority(p, all);
    orders_.insert(orders_.end(), order.begin(), order.end());
    nodes_.push_back(High{parent, g, h, -1, -1, hash_of(c), {}});
    append(v, Low{-1, -1, -1, 0, -1});
    return v;
  }

  void append(int32_t v, const Low& low) {
    const auto k = static_cast<int32_t>(lows_.size());
    lows_.push_back(low);
    High& node = nodes_[v];
    if (node.tail >= 0) {
      lows_[node.tail].next = k;
    } else {
      node.head = k;
    }
    node.tail = k;
  }

  // The constraints of low, root first (the reference's who and where tuples).
  void constraints(int32_t low, std::vector<int32_t>& who, std::vector<int32_t>& where) const {
    who.clear();
    where.clear();
    for (int32_t k = low; lows_[k].depth > 0; k = lows_[k].parent) {
      who.push_back(lows_[k].who);
      where.push_back(lows_[k].where);
    }
    std::reverse(who.begin(), who.end());
    std::reverse(where.begin(), where.end());
  }

  // The reference's _rewire: add the edge frm -> to, propagate cheaper costs breadth-first;
  // the nodes whose cost fell, in the order they fell.
  std::vector<int32_t> rewire(int32_t frm, int32_t to, int64_t cost) {
    nodes_[frm].neighbors.emplace_back(to, cost);
    std::deque<int32_t> queue{frm};
    std::vector<int32_t> cheaper;
    while (!queue.empty()) {
      const int32_t a = queue.front();
      queue.pop_front();
      for (const auto& [b, edge] : nodes_[a].neighbors) {
        const int64_t g = nodes_[a].g + edge;
        if (g < nodes_[b].g) {
          nodes_[b].g = g;
          nodes_[b].parent = a;
          queue.push_back(b);
          cheaper.push_back(b);
        }
      }
    }
    return cheaper;
  }

  // The configurations from the start to v along the best parents, (T, agents) int64.
  py::array_t<int64_t> visits(int32_t v) const {
    std::vector<int32_t> chain;
    for (int32_t u = v; u >= 0; u = nodes_[u].parent) chain.push_back(u);
    py::array_t<int64_t> out({static_cast<int64_t>(chain.size()), n_});
    int64_t* row = out.mutable_data();
    for (auto it = chain.rbegin(); it != chain.rend(); ++it, row += n_) {
      std::copy(config(*it), config(*it) + n_, row);
    }
    return out;
  }

  uint64_t hash_of(const int32_t* c) const {
    uint64_t h = 0x9e3779b97f4a7c15ULL;
    for (int64_t i = 0; i < n_; ++i) {
      const auto x = static_cast<uint64_t>(static_cast<uint32_t>(c[i]));
      h ^= x + 0x9e3779b97f4a7c15ULL + (h << 6) + (h >> 2);
    }
    h ^= h >> 33;  // splitmix's finaliser: the low bits pick the slot
    h *= 0xff51afd7ed558ccdULL;
    h ^= h >> 33;
    return h;
  }

  // The explored table: open addressing over node ids, kept at most half full.
  int32_t find(const int32_t* c, uint64_t hash) const {
    const std::size_t mask = slots_.size() - 1;
    for (std::size_t s = hash & mask;; s = (s + 1) & mask) {
      const int32_t v = slots_[s];
      if (v < 0) return -1;
      if (nodes_[v].hash == hash && std::equal(c, c + n_, config(v))) return v;
    }
  }

  void insert(int32_t v) {
    if (2 * (nodes_.size() + 1) > slots_.size()) {
      std::vector<int32_t> old(slots_.size() * 2, -1);
      old.swap(slots_);
      for (const int32_t u : old) {
        if (u >= 0) place(u);
      }
    }
    place(v);
  }

  void place(int32_t v) {
    const std::size_t mask = slots_.size() - 1;
    std::size_t s = nodes_[v].hash & mask;
    while (slots_[s] >= 0) s = (s + 1) & mask;
    slots_[s] = v;
  }

  PIBTGraph& graph_;
  const int64_t* dist_;
  int64_t cells_;
  int64_t n_;
  std::vector<int32_t> goals_;
  py::object permutation_;
  py::object random_;
  bool star_;
  bool swap_;
  std::vector<High> nodes_;
  std::vector<int32_t> configs_;   // n per node
  std::vector<double> priorities_;
  std::vector<int32_t> orders_;
  std::vector<Low> lows_;
  std::vector<int32_t> slots_;
};

}  // namespace

void bind_lacam(py::module_& m) {
  m.def(
      "lacam_search",
      [](PIBTGraph& graph, const Dist& dist, const std::vector<int32_t>& goals,
         const std::vector<int32_t>& start, const Priority& priority, const py::object& rng,
         bool star, bool swap, const py::object& clock, std::optional<double> deadline) {
        const auto n = static_cast<int64_t>(goals.size());
        if (n == 0 || dist.ndim() != 2 || dist.shape(0) != n || dist.shape(1) != graph.cells() ||
            static_cast<int64_t>(start.size()) != n || priority.ndim() != 1 ||
            priority.shape(0) != n) {
          throw std::invalid_argument(
              "lacam_search: agents, one start, goal and priority each, dist (agents, cells)");
        }
        for (const auto* cells : {&goals, &start}) {
          for (const int32_t c : *cells) {
            if (c < 0 || c >= graph.cells()) {
              throw std::invalid_argument("lacam_search: a cell out of range");
            }
          }
        }
        Search search(graph, dist, goals, rng, star, swap);
        return search.run(start, priority.data(), clock, deadline);
      },
      py::arg("graph"), py::arg("dist"), py::arg("goals"), py::arg("start"),
      py::arg("priority"), py::arg("rng"), py::arg("star"), py::arg("swap"), py::arg("clock"),
      py::arg("deadline"),
      "The loop of baselines.lacam.LaCAM.plan: (final visits or None, first visits or None, "
      "the clock when the first was found, high nodes, low nodes, exhausted, final loss).");
}

}  // namespace mapfcore
