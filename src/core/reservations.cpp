// The reservation table of baselines/hca.py in the core (see reservations.hpp).

#include "reservations.hpp"

#include <pybind11/pybind11.h>

#include <algorithm>
#include <cstdint>
#include <vector>

#include "core.hpp"
#include "intmap.hpp"

namespace mapfcore {

Reservations::Reservations(const SearchEnv& env) : env_(&env), cells_(env.cells_) {
  for (std::size_t c = 0; c + 1 < env.offsets_.size(); ++c) {
    if (env.offsets_[c + 1] - env.offsets_[c] > 7) dense_ok_ = false;  // bit 7 is kHeld
  }
}

void Reservations::reserve(const py::handle& path, int64_t t0, bool rest_there) {
  const std::vector<int32_t> cells = cells_of(path);
  const int64_t N = cells_;
  int64_t prev = -1;
  for (std::size_t k = 0; k < cells.size(); ++k) {
    const int64_t c = cells[k];
    const int64_t t = t0 + static_cast<int64_t>(k);
    vertex[t * N + c] = 1;
    if (k && c != prev) edge[(t * N + c) * N + prev] = 1;
    int64_t& seen = visits[c];
    if (seen < t + 1) seen = t + 1;
    prev = c;
  }
  const int64_t t_last = t0 + static_cast<int64_t>(cells.size()) - 1;
  max_t = std::max(max_t, t_last);
  if (rest_there) rest[cells.back()] = t_last;
  if (dense_ok_) densify(cells, t0);
}

void Reservations::densify(const std::vector<int32_t>& cells, int64_t t0) {
  if (t_lo_ < 0) t_lo_ = t0;
  if (t0 < t_lo_) return drop_dense();
  const int64_t N = cells_;
  const auto need = static_cast<std::size_t>((max_t - t_lo_ + 1) * N);
  if (dense_.size() < need) dense_.resize(need, 0);
  const int* offsets = env_->offsets_.data();
  const int* succ = env_->succ_.data();
  int64_t prev = -1;
  for (std::size_t k = 0; k < cells.size(); ++k) {
    const int64_t c = cells[k];
    uint8_t& b = dense_[static_cast<std::size_t>((t0 + static_cast<int64_t>(k) - t_lo_) * N + c)];
    b |= kHeld;
    if (k && c != prev) {
      // prev's index among c's successors; a jump from elsewhere is never looked up
      for (int j = 0; offsets[c] + j < offsets[c + 1]; ++j) {
        if (succ[offsets[c] + j] == prev) b |= static_cast<uint8_t>(1u << j);
      }
    }
    prev = c;
  }
}

void Reservations::drop_dense() {
  dense_ok_ = false;
  dense_.clear();
  dense_.shrink_to_fit();
}

const Reservations* dense_table(const py::handle& vertex, const py::handle& edge,
                                const SearchEnv& env) {
  if (!py::isinstance<MapView>(vertex) || !py::isinstance<MapView>(edge)) return nullptr;
  const auto& v = vertex.cast<const MapView&>();
  const auto& e = edge.cast<const MapView&>();
  if (v.table != e.table || v.map != &v.table->vertex || e.map != &e.table->edge) return nullptr;
  return v.table->env() == &env ? v.table : nullptr;
}

int64_t Reservations::rest_max() const {
  // a goal's rest may be overwritten, so the maximum is taken over what is there now
  int64_t top = -1;
  rest.for_each([&top](int64_t, int64_t t) { top = std::max(top, t); });
  return top;
}

const IntMap& read_set(const py::handle& items, IntMap& storage) {
  if (py::isinstance<MapView>(items)) return *items.cast<const MapView&>().map;
  storage = set_of(items);
  return storage;
}

const IntMap* read_rest(const py::object& rest, IntMap& storage) {
  if (rest.is_none()) return nullptr;
  if (py::isinstance<MapView>(rest)) return rest.cast<const MapView&>().map;
  storage = rest_of(rest);
  return &storage;
}

namespace {

py::list keys_of(const MapView& v) {
  py::list out;
  v.map->for_each([&out](int64_t key, int64_t) { out.append(py::int_(key)); });
  return out;
}

// The getter of a view of one map of the table; the view keeps the table alive.
template <IntMap Reservations::*Member>
py::cpp_function view_of() {
  return py::cpp_function([](const Reservations& r) { return MapView{&(r.*Member), &r}; },
                          py::keep_alive<0, 1>());
}

}  // namespace

void bind_reservations(py::module_& m) {
  py::class_<MapView>(m, "MapView")
      .def("__len__", [](const MapView& v) { return v.map->size(); })
      .def("__contains__", [](const MapView& v, int64_t key) { return v.map->contains(key); })
      .def("__iter__", [](const MapView& v) { return py::iter(keys_of(v)); })
      .def(
          "get",
          [](const MapView& v, int64_t key, const py::object& missing) -> py::object {
            const int64_t* value = v.map->find(key);
            return value ? py::int_(*value) : missing;
          },
          py::arg("key"), py::arg("default") = py::none());
  py::class_<Reservations>(m, "Reservations")
      .def(py::init<const SearchEnv&>(), py::arg("env"), py::keep_alive<1, 2>())
      .def("reserve", &Reservations::reserve, py::arg("path"), py::arg("t0"), py::arg("rest"))
      .def("last", &Reservations::last, py::arg("cell"))
      .def_property_readonly("rest_max", &Reservations::rest_max)
      .def_readonly("max_t", &Reservations::max_t)
      .def_property_readonly("vertex", view_of<&Reservations::vertex>())
      .def_property_readonly("edge", view_of<&Reservations::edge>())
      .def_property_readonly("rest", view_of<&Reservations::rest>());
}

}  // namespace mapfcore
