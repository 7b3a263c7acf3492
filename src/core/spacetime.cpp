// baselines._core: the compiled space-time A* (and focal) low level of baselines/spacetime.py.
//
// ``search`` is a line-for-line port of the loop in ``baselines.spacetime.plan_path`` (the
// reference): same node order, same FOCAL keys, same tie-breaking, so both give the same path.
// The FOCAL key that Python packs into one integer is kept here as the tuple it encodes.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <type_traits>
#include <utility>
#include <vector>

#include "core.hpp"
#include "intmap.hpp"
#include "reservations.hpp"

namespace mapfcore {

constexpr double kEps = 1e-9;

void CountTable::update(const py::handle& path, int64_t delta) { update(cells_of(path), delta); }

std::vector<int32_t> cells_of(const py::handle& path) {
  PyObject* seq = PySequence_Fast(path.ptr(), "a path is a sequence of cell ids");
  if (seq == nullptr) throw py::error_already_set();
  const Py_ssize_t len = PySequence_Fast_GET_SIZE(seq);
  std::vector<int32_t> out(static_cast<std::size_t>(len));
  for (Py_ssize_t t = 0; t < len; ++t) {
    const long c = PyLong_AsLong(PySequence_Fast_GET_ITEM(seq, t));
    if (c == -1 && PyErr_Occurred()) {
      Py_DECREF(seq);
      throw py::error_already_set();
    }
    out[static_cast<std::size_t>(t)] = static_cast<int32_t>(c);
  }
  Py_DECREF(seq);
  return out;
}

IntMap set_of(const py::handle& items) {
  IntMap out(static_cast<std::size_t>(py::len(items)));
  for (auto item : items) out[item.cast<int64_t>()] = 1;
  return out;
}

IntMap rest_of(const py::object& rest) {
  if (rest.is_none()) return IntMap(1);
  IntMap out(static_cast<std::size_t>(py::len(rest)));
  for (auto kv : py::reinterpret_borrow<py::dict>(rest)) {
    out[kv.first.cast<int64_t>()] = kv.second.cast<int64_t>();
  }
  return out;
}

namespace {

struct Node {
  int32_t cell;
  int32_t t;
  int32_t g;
  int32_t parent;
  int64_t conf;
  int64_t f;
  int64_t fc;  // focal conflicts
};

// The FOCAL key (a, b, c, index), smallest first; see _focal_keys in spacetime.py. Two
// layouts of the same order: Key3 holds the fields as they are; Key2 packs them into two
// words (a, sign-flipped, in hi; b, c, index in lo), which needs b, c < 2^16.
struct Key3 {
  int64_t a;
  int64_t b;
  int64_t c;
  uint32_t idx;
  static Key3 make(int64_t a, int64_t b, int64_t c, uint32_t idx) { return {a, b, c, idx}; }
  uint32_t index() const { return idx; }
  bool operator>(const Key3& o) const {
    if (a != o.a) return a > o.a;
    if (b != o.b) return b > o.b;
    if (c != o.c) return c > o.c;
    return idx > o.idx;
  }
};

struct Key2 {
  uint64_t hi;
  uint64_t lo;
  static Key2 make(int64_t a, int64_t b, int64_t c, uint32_t idx) {
    return {static_cast<uint64_t>(a) ^ (uint64_t{1} << 63),
            (static_cast<uint64_t>(b) << 48) | (static_cast<uint64_t>(c) << 32) | idx};
  }
  uint32_t index() const { return static_cast<uint32_t>(lo); }
  bool operator>(const Key2& o) const { return hi > o.hi || (hi == o.hi && lo > o.lo); }
};

// A binary min-heap (the FOCAL list). Its keys are distinct (they end in the node index), so
// it pops them in the same order as any other heap.
template <class K>
class MinHeap {
 public:
  void clear() { v_.clear(); }
  bool empty() const { return v_.empty(); }
  std::size_t size() const { return v_.size(); }
  std::vector<K>& items() { return v_; }
  void push(K k) {
    std::size_t i = v_.size();
    v_.push_back(k);
    K* a = v_.data();
    while (i > 0) {
      const std::size_t p = (i - 1) >> 1;
      if (!(a[p] > k)) break;
      a[i] = a[p];
      i = p;
    }
    a[i] = k;
  }
  K pop() {
    K* a = v_.data();
    const K top = a[0];
    const K last = v_.back();
    v_.pop_back();
    if (!v_.empty()) sift_down(a, 0, last, v_.size());
    return top;
  }
  void heapify() {
    const std::size_t n = v_.size();
    for (std::size_t s = n / 2; s-- > 0;) sift_down(v_.data(), s, v_[s], n);
  }

 private:
  // x into the hole at i of the heap a[0, n)
  static void sift_down(K* a, std::size_t i, const K x, std::size_t n) {
    while (true) {
      std::size_t c = 2 * i + 1;
      if (c >= n) break;
      if (c + 1 < n && a[c] > a[c + 1]) ++c;
      if (!(x > a[c])) break;
      a[i] = a[c];
      i = c;
    }
    a[i] = x;
  }

  std::vector<K> v_;
};

int bit_length(int64_t x) {
  int n = 0;
  while (x) {
    ++n;
    x >>= 1;
  }
  return n;
}

// The states (t, c) of t0 <= t <= S + 1 kept as a flat array at (t - t0) * N + c when there
// are at most this many, instead of hashed.
constexpr int64_t kFlatMax = int64_t{1} << 22;

// Storage that one search leaves to the next (capacity only; every search starts empty):
// the search runs at about a hundred nodes, where allocating and clearing were a large share.
struct Scratch {
  std::vector<Node> nodes;
  std::vector<uint8_t> status;
  std::vector<int64_t> cnt;
  std::vector<std::vector<uint32_t>> buckets;
  std::vector<uint32_t> waiting;
  MinHeap<Key2> focal2;
  MinHeap<Key3> focal3;
  // best as a flat array: (gen << 32) | node index, an entry of another gen is absent
  std::vector<uint64_t> flat;
  uint64_t gen = 0;
  IntMap best{1024};
};

thread_local Scratch shared_scratch;
thread_local bool scratch_busy = false;

// Marks the shared scratch in use for its lifetime; a search started meanwhile (from Python
// that the first one ran) gets its own.
struct ScratchLease {
  ScratchLease() : owner(!scratch_busy) {
    if (owner) scratch_busy = true;
  }
  ~ScratchLease() {
    if (owner) scratch_busy = false;
  }
  bool owner;
};

struct Args {
  const SearchEnv& env;
  int agent, goal, s;
  int64_t t0, gmax, hold, S, L, h0, cmax;
  const py::object &vertex, &edge, &rest;
  const CountTable* cat;
  int64_t catmax;
  bool rest_conflicts, stay;
  double w;
  int64_t flex;
  bool has_t_end;
  int64_t t_end;
  bool has_deadline;
  double deadline;
  int64_t budget;
  const py::object& clock;
};

template <class Key, bool kFlat>
py::tuple run(const Args& A, Scratch& sc) {
  const SearchEnv& env = A.env;
  const int goal = A.goal;
  const int s = A.s;
  const int64_t t0 = A.t0, gmax = A.gmax, hold = A.hold, S = A.S, L = A.L, h0 = A.h0;
  const int64_t cmax = A.cmax, catmax = A.catmax, flex = A.flex, t_end = A.t_end;
  const int64_t budget = A.budget;
  const bool has_t_end = A.has_t_end, has_deadline = A.has_deadline;
  const bool rest_conflicts = A.rest_conflicts;
  const double w = A.w, deadline = A.deadline;
  const CountTable* cat = A.cat;
  const int64_t N = env.cells_;
  const int32_t* h = env.h_.at(static_cast<std::size_t>(A.agent)).data();
  const int* offsets = env.offsets_.data();
  const int* succ = env.succ_.data();
  // HCA*'s reservations are read in place (MapView); Python sets are converted per call
  IntMap converted[3];
  const IntMap& vset = read_set(A.vertex, converted[0]);
  const IntMap& eset = read_set(A.edge, converted[1]);
  const IntMap* rmap = read_rest(A.rest, converted[2]);
  const Reservations* dense = dense_table(A.vertex, A.edge, env);

  // fut[t]: the other agents' visits of the goal after time t (stay), as _later_visits.
  std::vector<int64_t> fut;
  if (A.stay && cat != nullptr) {
    std::vector<int64_t> visits(static_cast<std::size_t>(catmax + 1));
    bool any = false;
    for (int64_t t = 0; t <= catmax; ++t) {
      visits[t] = cat->V.get(t * N + goal, 0);
      any = any || visits[t] != 0;
    }
    if (any) {
      fut.assign(static_cast<std::size_t>(S + 2), 0);
      int64_t acc = 0;
      for (int64_t t = catmax; t >= 0; --t) {
        fut[t] = acc;
        acc += visits[t];
      }
    }
  }
  const bool has_fut = !fut.empty();
  auto focal_bound = [&](int64_t f) {
    return std::max(static_cast<int64_t>(std::floor(w * static_cast<double>(f) + kEps)), flex);
  };

  const int64_t gtop = (int64_t{1} << bit_length(std::max<int64_t>(gmax + 2, 2))) - 1;
  int64_t base = 0;
  if (has_fut) base = fut[std::min(t0 + focal_bound(h0), S + 1)];
  int64_t c0 = base;
  if (has_fut && s == goal && t0 >= hold) c0 = fut[std::min(t0, S + 1)];

  std::vector<Node>& nodes = sc.nodes;
  nodes.clear();
  nodes.push_back({s, static_cast<int32_t>(t0), 0, -1, 0, h0, c0});
  std::vector<uint8_t>& status = sc.status;  // 0 open, 1 closed, 2 superseded
  status.assign(1, 0);
  // best: the (t, cell) -> node index map
  uint64_t* flat = nullptr;
  uint64_t tag = 0;
  IntMap& best = sc.best;
  if constexpr (kFlat) {
    const auto area = static_cast<std::size_t>((S + 2 - t0) * N);
    if (sc.flat.size() < area) sc.flat.resize(area, 0);
    if (++sc.gen >> 32) {  // the tags ran out: start over
      std::fill(sc.flat.begin(), sc.flat.end(), 0);
      sc.gen = 1;
    }
    flat = sc.flat.data();
    tag = sc.gen << 32;
    flat[s] = tag;  // node 0 at (t0, s)
  } else {
    best.reset(1024);
    best[t0 * N + s] = 0;
  }
  MinHeap<Key>& focal = [&]() -> MinHeap<Key>& {
    if constexpr (std::is_same_v<Key, Key2>) {
      return sc.focal2;
    } else {
      return sc.focal3;
    }
  }();
  focal.clear();
  focal.push(Key::make(c0, h0, gtop, 0));
  std::vector<std::vector<uint32_t>>& buckets = sc.buckets;
  for (auto& b : buckets) b.clear();
  std::vector<int64_t>& cnt = sc.cnt;
  cnt.assign(static_cast<std::size_t>(h0) + 64, 0);
  auto cnt_at = [&](int64_t f) -> int64_t& {
    if (static_cast<std::size_t>(f) >= cnt.size()) cnt.resize(static_cast<std::size_t>(f) + 64, 0);
    return cnt[f];
  };
  cnt_at(h0) = 1;
  int64_t live = 1;
  int64_t fmin = h0;
  int64_t bound = focal_bound(fmin);
  int64_t expanded = 0;
  bool greedy = false;
  int64_t goal_node = -1;
  auto key_of = [&](uint32_t j) -> Key {
    const Node& n = nodes[j];
    if (greedy) return Key::make(n.f, gtop - n.g, std::min(n.fc, gtop), j);
    return Key::make(n.fc, n.f, gtop - n.g, j);
  };
  auto done = [&](int code) -> py::tuple {
    if (code != 0) return py::make_tuple(code, py::none(), fmin, expanded);
    std::vector<int32_t> path;  // read out before Python may run (and start a search)
    for (int64_t i = goal_node; i >= 0; i = nodes[i].parent) path.push_back(nodes[i].cell);
    py::tuple cells(path.size());
    for (std::size_t k = 0; k < path.size(); ++k) {
      cells[k] = py::int_(path[path.size() - 1 - k]);
    }
    return py::make_tuple(code, cells, fmin, expanded);
  };

  while (true) {
    if (cnt_at(fmin) == 0) {
      if (live == 0) return done(1);
      while (cnt_at(fmin) == 0) ++fmin;
      int64_t nb = focal_bound(fmin);
      if (nb > bound) {
        for (int64_t f = bound + 1; f <= nb; ++f) {
          if (static_cast<std::size_t>(f) >= buckets.size()) break;
          std::vector<uint32_t>& waiting = sc.waiting;
          waiting.clear();
          waiting.swap(buckets[f]);
          for (uint32_t j : waiting) {
            if (status[j]) continue;
            focal.push(key_of(j));
          }
        }
        bound = nb;
      }
    }
    if (focal.empty()) return done(1);
    const uint32_t i = focal.pop().index();
    if (status[i]) continue;
    const Node node = nodes[i];
    if (node.cell == goal && node.t >= hold) {
      goal_node = i;
      break;
    }
    if (has_t_end && node.t >= t_end) {
      goal_node = i;
      break;
    }
    status[i] = 1;
    --live;
    --cnt[node.f];
    ++expanded;
    if (!(expanded & 1023) && has_deadline && A.clock().cast<double>() > deadline) return done(2);
    if (expanded == budget) {
      // past the budget, deepest-first among minimal f (see plan_path)
      greedy = true;
      std::vector<Key>& items = focal.items();
      std::size_t kept = 0;
      for (const Key& k : items) {
        if (!status[k.index()]) items[kept++] = key_of(k.index());
      }
      items.resize(kept);
      focal.heapify();
    }
    const int64_t ng = node.g + 1;
    if (ng > gmax) continue;
    const bool collapsed = node.t > S;
    const int64_t nt = collapsed ? node.t : node.t + 1;
    const bool check = nt <= cmax;
    const bool use_cat = cat != nullptr && nt <= catmax;
    const int64_t cell = node.cell;
    const uint8_t* row = dense != nullptr && check ? dense->row(nt) : nullptr;
    const int64_t hfloor = L - ng;  // h below it counts as it
    uint64_t* frow = nullptr;
    if constexpr (kFlat) frow = flat + (nt - t0) * N;
    const int m0 = offsets[cell];
    const int m1 = offsets[cell + 1];
    for (int m = m0; m < m1; ++m) {
      const int64_t nc = succ[m];
      if (nc == cell && collapsed) continue;
      if (row != nullptr) {  // the same two checks, on the table's dense bytes
        if (row[nc] & Reservations::kHeld) continue;
        if (nc != cell && (row[cell] >> (m - m0)) & 1) continue;
      } else if (check) {
        if (vset.contains(nt * N + nc)) continue;
        if (nc != cell && eset.contains((nt * N + cell) * N + nc)) continue;
      }
      if (rmap != nullptr) {
        const int64_t* r0 = rmap->find(nc);
        if (r0 != nullptr && nt >= *r0) continue;
      }
      int64_t hv = h[nc];
      if (hv < 0) continue;
      if (hfloor > hv) hv = hfloor;
      const int64_t nf = ng + hv;
      if (nf > gmax) continue;
      int64_t nconf = node.conf;
      if (use_cat) {
        nconf += cat->V.get(nt * N + nc, 0);
        if (nc != cell) nconf += cat->E.get((nt * N + nc) * N + cell, 0);
      }
      if (rest_conflicts) {
        const int64_t rr = cat->rest.get(nc, 0);  // T + 1, 0: none
        if (rr != 0 && nt > rr - 1) nconf += 1;
      }
      int64_t j = -1;
      const int64_t sk = nt * N + nc;
      if constexpr (kFlat) {
        const uint64_t e = frow[nc];
        if ((e & ~uint64_t{0xFFFFFFFF}) == tag) j = static_cast<uint32_t>(e);
      } else {
        const int64_t* jj = best.find(sk);
        if (jj != nullptr) j = *jj;
      }
      if (j >= 0) {
        const Node& old = nodes[j];
        if (old.g < ng || (old.g == ng && old.conf <= nconf)) continue;
        if (!status[j]) {
          status[j] = 2;
          --live;
          --cnt[old.f];
        }
      }
      const auto idx = static_cast<uint32_t>(nodes.size());
      int64_t fc = nconf + base;
      if (has_fut && nc == goal && nt >= hold) fc = nconf + fut[nt];
      nodes.push_back({static_cast<int32_t>(nc), static_cast<int32_t>(nt),
                       static_cast<int32_t>(ng), static_cast<int32_t>(i), nconf, nf, fc});
      status.push_back(0);
      if constexpr (kFlat) {
        frow[nc] = tag | idx;
      } else {
        best[sk] = idx;
      }
      ++cnt_at(nf);
      ++live;
      if (nf <= bound) {
        focal.push(key_of(idx));
      } else {
        if (static_cast<std::size_t>(nf) >= buckets.size()) buckets.resize(nf + 64);
        buckets[nf].push_back(idx);
      }
    }
  }
  return done(0);
}

}  // namespace

// Returns (code, path, f_min, expanded): code 0 found, 1 no path, 2 deadline passed.
py::tuple search(const SearchEnv& env, int agent, int goal, int s, int64_t t0, int64_t gmax,
                 int64_t hold, int64_t S, int64_t L, int64_t h0, int64_t cmax,
                 const py::object& vertex, const py::object& edge, const py::object& rest,
                 const CountTable* cat, int64_t catmax, bool rest_conflicts, bool stay, double w,
                 int64_t flex, bool has_t_end, int64_t t_end, bool has_deadline, double deadline,
                 int64_t budget, const py::object& clock) {
  const Args args{env,    agent,  goal,     s,     t0,   gmax,           hold,
                  S,      L,      h0,       cmax,  vertex, edge,         rest,
                  cat,    catmax, rest_conflicts, stay, w,    flex,      has_t_end,
                  t_end,  has_deadline, deadline, budget, clock};
  const ScratchLease lease;
  std::unique_ptr<Scratch> own;
  if (!lease.owner) own = std::make_unique<Scratch>();
  Scratch& sc = lease.owner ? shared_scratch : *own;
  const int64_t gtop = (int64_t{1} << bit_length(std::max<int64_t>(gmax + 2, 2))) - 1;
  const bool packed = gtop < (int64_t{1} << 16) && h0 >= 0 && h0 <= gtop;
  const bool flat = S + 2 - t0 > 0 && (S + 2 - t0) * static_cast<int64_t>(env.cells_) <= kFlatMax;
  if (packed) return flat ? run<Key2, true>(args, sc) : run<Key2, false>(args, sc);
  return flat ? run<Key3, true>(args, sc) : run<Key3, false>(args, sc);
}

}  // namespace mapfcore

PYBIND11_MODULE(_core, m) {
  using namespace mapfcore;
  m.doc() =
      "The compiled search core of the baselines (space-time A*, MDDs, conflict tables, "
      "PIBT, LaCAM, vertex covers).";
  py::class_<SearchEnv>(m, "SearchEnv")
      .def(py::init<const std::vector<std::vector<int>>&, int, int>(), py::arg("moves"),
           py::arg("cells"), py::arg("agents"))
      .def_static(
          "from_table",
          [](const py::array_t<int64_t, py::array::c_style | py::array::forcecast>& table,
             int agents) {
            if (table.ndim() != 2 || table.shape(1) != 4) {
              throw std::invalid_argument("SearchEnv.from_table: a (cells, 4) table expected");
            }
            return SearchEnv(table.data(), static_cast<int>(table.shape(0)), agents);
          },
          py::arg("table"), py::arg("agents"))
      .def("has_h", &SearchEnv::has_h, py::arg("agent"))
      .def(
          "set_h",
          [](SearchEnv& env, int agent, const py::array_t<int32_t, py::array::c_style |
                                                                py::array::forcecast>& h) {
            env.set_h(agent, std::vector<int32_t>(h.data(), h.data() + h.size()));
          },
          py::arg("agent"), py::arg("h"));
  py::class_<CountTable>(m, "CountTable")
      .def(py::init<int64_t>(), py::arg("cells"))
      .def("add", &CountTable::add, py::arg("path"))
      .def("remove", &CountTable::remove, py::arg("path"))
      .def("set_rest", &CountTable::set_rest, py::arg("cell"), py::arg("t"))
      .def("del_rest", &CountTable::del_rest, py::arg("cell"));
  m.def("search", &search, "The loop of baselines.spacetime.plan_path (see there).");
  bind_mdd(m);
  bind_conflicts(m);
  bind_pibt(m);
  bind_cover(m);
  bind_classify(m);
  bind_distances(m);
  bind_reservations(m);
  bind_lacam(m);
}
