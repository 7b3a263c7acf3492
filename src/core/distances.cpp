// Breadth-first distance maps on a 4-connected grid: the compiled twin of
// mapfbench.grid.Grid.distance_maps (scipy's unweighted shortest paths), which stays the
// reference. Distances on a unit graph are unique, so both give the same array.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <algorithm>
#include <cstdint>
#include <stdexcept>
#include <vector>

#include "core.hpp"

namespace mapfcore {

namespace {

using Blocked = py::array_t<bool, py::array::c_style>;
using Sources = py::array_t<int64_t, py::array::c_style | py::array::forcecast>;

// out[k, cell]: steps from sources[k] to cell, -1 where blocked or unreachable.
py::array_t<int64_t> distance_maps(const Blocked& blocked, const Sources& sources) {
  if (blocked.ndim() != 2 || sources.ndim() != 1) {
    throw std::invalid_argument("distance_maps: blocked (H, W) and sources (k,) expected");
  }
  const int64_t rows = blocked.shape(0);
  const int64_t cols = blocked.shape(1);
  const int64_t cells = rows * cols;
  const int64_t k = sources.shape(0);
  const bool* wall = blocked.data();
  const int64_t* src = sources.data();
  for (int64_t j = 0; j < k; ++j) {
    if (src[j] < 0 || src[j] >= cells || wall[src[j]]) {
      throw std::invalid_argument("distance_maps: a source is off the map or blocked");
    }
  }
  py::array_t<int64_t> out({k, cells});
  int64_t* all = out.mutable_data();
  {
    py::gil_scoped_release free_gil;  // pure C++ from here on
    // each free cell's free neighbours, once for all sources (-1 pads to four)
    std::vector<int32_t> around(static_cast<std::size_t>(cells) * 4, -1);
    for (int64_t c = 0; c < cells; ++c) {
      if (wall[c]) continue;
      const int64_t r = c / cols;
      const int64_t q = c % cols;
      int32_t* a = &around[static_cast<std::size_t>(c) * 4];
      if (r > 0 && !wall[c - cols]) *a++ = static_cast<int32_t>(c - cols);
      if (r + 1 < rows && !wall[c + cols]) *a++ = static_cast<int32_t>(c + cols);
      if (q > 0 && !wall[c - 1]) *a++ = static_cast<int32_t>(c - 1);
      if (q + 1 < cols && !wall[c + 1]) *a++ = static_cast<int32_t>(c + 1);
    }
    std::vector<int32_t> queue(static_cast<std::size_t>(cells));
    for (int64_t j = 0; j < k; ++j) {
      int64_t* d = all + j * cells;
      std::fill(d, d + cells, int64_t{-1});
      std::size_t head = 0;
      std::size_t tail = 0;
      d[src[j]] = 0;
      queue[tail++] = static_cast<int32_t>(src[j]);
      while (head < tail) {
        const int32_t c = queue[head++];
        const int64_t next = d[c] + 1;
        const int32_t* a = &around[static_cast<std::size_t>(c) * 4];
        for (int m = 0; m < 4 && a[m] >= 0; ++m) {
          if (d[a[m]] < 0) {
            d[a[m]] = next;
            queue[tail++] = a[m];
          }
        }
      }
    }
  }
  return out;
}

}  // namespace

void bind_distances(py::module_& m) {
  m.def("distance_maps", &distance_maps, py::arg("blocked"), py::arg("sources"),
        "Grid.distance_maps by breadth-first search: (len(sources), H * W), -1 unreachable.");
}

}  // namespace mapfcore
