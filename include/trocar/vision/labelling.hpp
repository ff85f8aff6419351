// Sparse labelling of the detector's candidate pixels into blobs (Krupa 2003 §III): runs of
// consecutive candidates joined by union-find with the overlapping runs of their field two rows
// above (8-connectivity within a field), and each connected set's box, weights and moments.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <span>

#include "trocar/vision/blob.hpp"

namespace trocar::vision {

/// A run of consecutive candidates on row y, columns x0..x1: candidates [first, first + count),
/// its union-find parent (a run index) and its set's index.
struct CandidateRun {
  int y, x0, x1, first, count, parent, acc;
};
/// A connected set: weighted sums (sw, swx, swy), count, box, a field free for the caller (root),
/// and the unweighted moments of the shape test.
struct CandidateSet {
  double sw, swx, swy;
  int n, x0, y0, x1, y1;
  int root;
  double sx, sy, sxx, syy, sxy;
};

/// The root of run i (path halving).
[[nodiscard]] inline int find_run(CandidateRun* runs, int i) noexcept {
  while (runs[i].parent != i) {
    CandidateRun& r = runs[i];
    r.parent = runs[r.parent].parent;
    i = r.parent;
  }
  return i;
}
/// Joins the sets of runs a and b; the smaller index becomes the root.
inline void unite_runs(CandidateRun* runs, int a, int b) noexcept {
  a = find_run(runs, a);
  b = find_run(runs, b);
  if (a == b) return;
  if (a < b)
    runs[b].parent = a;
  else
    runs[a].parent = b;
}

/// Runs of consecutive candidates cand[0, region_ends.back()) (per region, each ending at its entry
/// of region_ends, in raster order) for which take(c) holds, joined into sets (union-find in runs):
/// a run and a run of its field two rows above that overlap or touch. Returns the number of runs.
template <class Take>
int join_runs(const BlobPixel* cand, std::span<const int> region_ends, CandidateRun* runs,
              Take take) noexcept {
  int nruns = 0;
  int begin = 0;
  for (const int end : region_ends) {
    // Per parity: the range of runs of the last row of that parity seen in this region.
    std::array<int, 2> prev_b{0, 0}, prev_e{0, 0}, prev_y{-10, -10};
    int row_y = -10, row_b = nruns;
    for (int i = begin; i < end;) {
      const BlobPixel& c = cand[i];
      if (!take(c)) {
        ++i;
        continue;
      }
      if (c.y != row_y) {
        if (row_y >= 0) {
          const std::size_t p = static_cast<std::size_t>(row_y & 1);
          prev_b[p] = row_b;
          prev_e[p] = nruns;
          prev_y[p] = row_y;
        }
        row_y = c.y;
        row_b = nruns;
      }
      int j = i + 1;
      while (j < end && take(cand[j]) && cand[j].y == c.y && cand[j].x == cand[j - 1].x + 1) ++j;
      CandidateRun run{c.y, c.x, cand[j - 1].x, i, j - i, nruns, 0};
      runs[nruns] = run;
      const std::size_t p = static_cast<std::size_t>(c.y & 1);
      if (prev_y[p] == c.y - 2) {
        for (int k = prev_b[p]; k < prev_e[p]; ++k) {
          const CandidateRun& q = runs[k];
          if (q.x1 + 1 < run.x0) continue;
          if (q.x0 > run.x1 + 1) break;
          unite_runs(runs, k, nruns);
        }
      }
      ++nruns;
      i = j;
    }
    begin = end;
  }
  return nruns;
}

/// Per set of the runs [0, nruns) (their acc set here): box, count, moments and the centroid
/// weighted by sign * response, in sets. unite_runs() keeps the smaller index as root, so a run's
/// root precedes it. Returns the number of sets.
inline int accumulate_sets(const BlobPixel* cand, CandidateRun* runs, int nruns, double sign,
                           CandidateSet* sets) noexcept {
  int nacc = 0;
  for (int k = 0; k < nruns; ++k) {
    const int root = find_run(runs, k);
    CandidateRun& r = runs[k];
    if (root == k) {
      r.acc = nacc;
      sets[nacc++] = CandidateSet{0.0, 0.0, 0.0, 0, r.x0, r.y, r.x1, r.y, -1, 0.0, 0.0, 0.0, 0.0, 0.0};
    } else {
      r.acc = runs[root].acc;
    }
    CandidateSet& s = sets[r.acc];
    s.n += r.count;
    s.x0 = std::min(s.x0, r.x0);
    s.x1 = std::max(s.x1, r.x1);
    s.y0 = std::min(s.y0, r.y);
    s.y1 = std::max(s.y1, r.y);
    for (int i = r.first; i < r.first + r.count; ++i) {
      const BlobPixel& c = cand[i];
      const double w = sign * static_cast<double>(c.response);
      s.sw += w;
      s.swx += w * c.x;
      s.swy += w * c.y;
      s.sx += c.x;
      s.sy += c.y;
      s.sxx += static_cast<double>(c.x) * c.x;
      s.syy += static_cast<double>(c.y) * c.y;
      s.sxy += static_cast<double>(c.x) * c.y;
    }
  }
  return nacc;
}

/// sqrt of the ratio of the principal second moments of a set's pixels (its unweighted moments).
[[nodiscard]] inline double set_elongation(const CandidateSet& s) noexcept {
  const double inv = 1.0 / s.n;
  const double mx = s.sx * inv, my = s.sy * inv;
  // The field samples every other row: add the row quantisation of the continuous shape.
  const double cxx = s.sxx * inv - mx * mx + 1.0 / 12.0;
  const double cyy = s.syy * inv - my * my + 4.0 / 12.0;
  const double cxy = s.sxy * inv - mx * my;
  const double tr = cxx + cyy, det = cxx * cyy - cxy * cxy;
  const double disc = std::sqrt(std::max(0.0, 0.25 * tr * tr - det));
  const double l1 = 0.5 * tr + disc, l2 = std::max(1e-9, 0.5 * tr - disc);
  return std::sqrt(l1 / l2);
}

}  // namespace trocar::vision
