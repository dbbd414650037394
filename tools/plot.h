// Small line plots written as SVG (for documents) and PNG (for a quick look), no plotting library.
#pragma once

#include <array>
#include <string>
#include <vector>

namespace d3vo {

struct PlotSeries {
  std::string label;
  std::vector<double> x, y;
  std::array<int, 3> rgb = {31, 119, 180};
  bool dashed = false;
  bool mark_start = false;  // Draw a dot at the first point.
  bool markers = false;     // Small dots at every point instead of a line (keyframe positions, events).
  // Per-point colours (same length as x): segment i-1 -> i (or dot i) takes colours[i]; empty: rgb.
  std::vector<std::array<int, 3>> colours;
};

// A line series named `label` in colour `rgb`.
PlotSeries Series(std::string label, std::array<int, 3> rgb);

struct PlotSpec {
  std::string title;
  std::string x_label;
  std::string y_label;
  bool equal_aspect = false;  // Same metres per pixel on both axes (trajectory views).
  int width = 900;
  int height = 640;
  std::vector<PlotSeries> series;
};

// The plot as an SVG document.
std::string RenderSvg(const PlotSpec& spec);
// Writes <path_stem>.svg and <path_stem>.png. Throws IoError when a file cannot be written.
void WritePlot(const PlotSpec& spec, const std::string& path_stem);

// A colour for `value` in [0, 1] on a blue - yellow - red scale (clamped): errors, uncertainty.
std::array<int, 3> ScaleColour(double value);

// Text for SVG and HTML: <, >, & and " escaped.
std::string EscapeMarkup(const std::string& text);

// Tick positions covering [lo, hi] with a 1-2-5 step (about `target` ticks).
std::vector<double> NiceTicks(double lo, double hi, int target = 6);

}  // namespace d3vo
