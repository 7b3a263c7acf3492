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
#include <functional>
#include <utility>
#include <vector>

#include "core.hpp"
#include "intmap.hpp"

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

// The FOCAL key (a, b, c, index), smallest first; see _focal_keys in spacetime.py.
struct Key {
  int64_t a;
  int64_t b;
  int64_t c;
  uint32_t idx;
  bool operator>(const Key& o) const {
    if (a != o.a) return a > o.a;
    if (b != o.b) return b > o.b;
    if (c != o.c) return c > o.c;
    return idx > o.idx;
  }
};

int bit_length(int64_t x) {
  int n = 0;
  while (x) {
    ++n;
    x >>= 1;
  }
  return n;
}

}  // namespace

// Returns (code, path, f_min, expanded): code 0 found, 1 no path, 2 deadline passed.
py::tuple search(const SearchEnv& env, int agent, int goal, int s, int64_t t0, int64_t gmax,
                 int64_t hold, int64_t S, int64_t L, int64_t h0, int64_t cmax,
                 const py::object& vertex, const py::object& edge, const py::object& rest,
                 const CountTable* cat, int64_t catmax, bool rest_conflicts, bool stay, double w,
                 int64_t flex, bool has_t_end, int64_t t_end, bool has_deadline, double deadline,
                 int64_t budget, const py::object& clock) {
  const int64_t N = env.cells_;
  const int32_t* h = env.h_.at(static_cast<std::size_t>(agent)).data();
  const int* offsets = env.offsets_.data();
  const int* succ = env.succ_.data();
  IntMap vset = set_of(vertex);
  IntMap eset = set_of(edge);
  const bool has_rest = !rest.is_none();
  const IntMap rmap = rest_of(rest);

  // fut[t]: the other agents' visits of the goal after time t (stay), as _later_visits.
  std::vector<int64_t> fut;
  if (stay && cat != nullptr) {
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

  std::vector<Node> nodes;
  nodes.reserve(1024);
  nodes.push_back({s, static_cast<int32_t>(t0), 0, -1, 0, h0, c0});
  std::vector<uint8_t> status(1, 0);  // 0 open, 1 closed, 2 superseded
  IntMap best(1024);
  best[t0 * N + s] = 0;
  std::vector<Key> focal{{c0, h0, gtop, 0}};
  std::vector<std::vector<uint32_t>> buckets;
  std::vector<int64_t> cnt;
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
  const std::greater<Key> later;
  auto key_of = [&](uint32_t j) -> Key {
    const Node& n = nodes[j];
    if (greedy) return {n.f, gtop - n.g, std::min(n.fc, gtop), j};
    return {n.fc, n.f, gtop - n.g, j};
  };
  auto done = [&](int code) -> py::tuple {
    if (code != 0) return py::make_tuple(code, py::none(), fmin, expanded);
    std::size_t len = 0;
    for (int64_t i = goal_node; i >= 0; i = nodes[i].parent) ++len;
    py::tuple cells(len);
    for (int64_t i = goal_node; i >= 0; i = nodes[i].parent) {
      cells[--len] = py::int_(nodes[i].cell);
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
          std::vector<uint32_t> waiting;
          waiting.swap(buckets[f]);
          for (uint32_t j : waiting) {
            if (status[j]) continue;
            focal.push_back(key_of(j));
            std::push_heap(focal.begin(), focal.end(), later);
          }
        }
        bound = nb;
      }
    }
    if (focal.empty()) return done(1);
    std::pop_heap(focal.begin(), focal.end(), later);
    const uint32_t i = focal.back().idx;
    focal.pop_back();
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
    --cnt_at(node.f);
    ++expanded;
    if (!(expanded & 1023) && has_deadline && clock().cast<double>() > deadline) return done(2);
    if (expanded == budget) {
      // past the budget, deepest-first among minimal f (see plan_path)
      greedy = true;
      std::vector<Key> rekeyed;
      rekeyed.reserve(focal.size());
      for (const Key& k : focal) {
        if (!status[k.idx]) rekeyed.push_back(key_of(k.idx));
      }
      focal.swap(rekeyed);
      std::make_heap(focal.begin(), focal.end(), later);
    }
    const int64_t ng = node.g + 1;
    if (ng > gmax) continue;
    const bool collapsed = node.t > S;
    const int64_t nt = collapsed ? node.t : node.t + 1;
    const bool check = nt <= cmax;
    const bool use_cat = cat != nullptr && nt <= catmax;
    const int64_t cell = node.cell;
    for (int m = offsets[cell]; m < offsets[cell + 1]; ++m) {
      const int64_t nc = succ[m];
      if (nc == cell && collapsed) continue;
      if (check) {
        if (vset.contains(nt * N + nc)) continue;
        if (nc != cell && eset.contains((nt * N + cell) * N + nc)) continue;
      }
      if (has_rest) {
        const int64_t* r0 = rmap.find(nc);
        if (r0 != nullptr && nt >= *r0) continue;
      }
      int64_t hv = h[nc];
      if (hv < 0) continue;
      if (L - ng > hv) hv = L - ng;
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
      const int64_t sk = nt * N + nc;
      const int64_t* jj = best.find(sk);
      if (jj != nullptr) {
        const int64_t j = *jj;
        const Node& old = nodes[j];
        if (old.g < ng || (old.g == ng && old.conf <= nconf)) continue;
        if (!status[j]) {
          status[j] = 2;
          --live;
          --cnt_at(old.f);
        }
      }
      const auto idx = static_cast<uint32_t>(nodes.size());
      int64_t fc = nconf + base;
      if (has_fut && nc == goal && nt >= hold) fc = nconf + fut[nt];
      nodes.push_back({static_cast<int32_t>(nc), static_cast<int32_t>(nt),
                       static_cast<int32_t>(ng), static_cast<int32_t>(i), nconf, nf, fc});
      status.push_back(0);
      best[sk] = idx;
      ++cnt_at(nf);
      ++live;
      if (nf <= bound) {
        focal.push_back(key_of(idx));
        std::push_heap(focal.begin(), focal.end(), later);
      } else {
        if (static_cast<std::size_t>(nf) >= buckets.size()) buckets.resize(nf + 64);
        buckets[nf].push_back(idx);
      }
    }
  }
  return done(0);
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
  bind_lacam(m);
}
