#include "tools/plot.h"

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <limits>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "common/error.h"
#include "common/files.h"

namespace d3vo {
namespace {

constexpr int kLeft = 90, kRight = 30, kTop = 50, kBottom = 65;

struct Frame {
  double x_lo, x_hi, y_lo, y_hi;
  int width, height;
  double PixelX(double x) const { return kLeft + (x - x_lo) / (x_hi - x_lo) * (width - kLeft - kRight); }
  double PixelY(double y) const { return height - kBottom - (y - y_lo) / (y_hi - y_lo) * (height - kTop - kBottom); }
};

Frame ComputeFrame(const PlotSpec& spec) {
  double x_lo = std::numeric_limits<double>::infinity(), x_hi = -x_lo, y_lo = x_lo, y_hi = -x_lo;
  for (const PlotSeries& s : spec.series) {
    for (size_t i = 0; i < s.x.size() && i < s.y.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
      x_lo = std::min(x_lo, s.x[i]);
      x_hi = std::max(x_hi, s.x[i]);
      y_lo = std::min(y_lo, s.y[i]);
      y_hi = std::max(y_hi, s.y[i]);
    }
  }
  if (!std::isfinite(x_lo)) x_lo = 0, x_hi = 1, y_lo = 0, y_hi = 1;
  const auto pad = [](double* lo, double* hi) {
    const double span = std::max(*hi - *lo, 1e-9 * std::max(1.0, std::abs(*hi)));
    const double extra = span < 1e-6 ? 0.5 : 0.05 * span;
    *lo -= extra;
    *hi += extra;
  };
  pad(&x_lo, &x_hi);
  pad(&y_lo, &y_hi);
  Frame frame{x_lo, x_hi, y_lo, y_hi, spec.width, spec.height};
  if (spec.equal_aspect) {
    const double px_w = spec.width - kLeft - kRight, px_h = spec.height - kTop - kBottom;
    const double per_px = std::max((x_hi - x_lo) / px_w, (y_hi - y_lo) / px_h);
    const double cx = 0.5 * (x_lo + x_hi), cy = 0.5 * (y_lo + y_hi);
    frame.x_lo = cx - 0.5 * per_px * px_w;
    frame.x_hi = cx + 0.5 * per_px * px_w;
    frame.y_lo = cy - 0.5 * per_px * px_h;
    frame.y_hi = cy + 0.5 * per_px * px_h;
  }
  return frame;
}

std::string TickLabel(double v, double step) {
  std::ostringstream out;
  const int decimals = std::max(0, static_cast<int>(-std::floor(std::log10(step) + 1e-9)));
  out << std::fixed << std::setprecision(decimals) << (std::abs(v) < 1e-12 * step ? 0.0 : v);
  return out.str();
}

std::string Rgb(const std::array<int, 3>& c) {
  return "rgb(" + std::to_string(c[0]) + "," + std::to_string(c[1]) + "," + std::to_string(c[2]) + ")";
}

cv::Mat RenderPng(const PlotSpec& spec) {
  const Frame f = ComputeFrame(spec);
  cv::Mat image(spec.height, spec.width, CV_8UC3, cv::Scalar(255, 255, 255));
  const cv::Scalar grid(225, 225, 225), axis(60, 60, 60);
  const auto font = cv::FONT_HERSHEY_SIMPLEX;
  const std::vector<double> xt = NiceTicks(f.x_lo, f.x_hi), yt = NiceTicks(f.y_lo, f.y_hi);
  const double xstep = xt.size() > 1 ? xt[1] - xt[0] : 1, ystep = yt.size() > 1 ? yt[1] - yt[0] : 1;
  for (double x : xt) {
    const int px = static_cast<int>(std::lround(f.PixelX(x)));
    cv::line(image, {px, kTop}, {px, spec.height - kBottom}, grid, 1);
    const std::string label = TickLabel(x, xstep);
    cv::putText(image, label, {px - 4 * static_cast<int>(label.size()), spec.height - kBottom + 18}, font, 0.42, axis,
                1, cv::LINE_AA);
  }
  for (double y : yt) {
    const int py = static_cast<int>(std::lround(f.PixelY(y)));
    cv::line(image, {kLeft, py}, {spec.width - kRight, py}, grid, 1);
    const std::string label = TickLabel(y, ystep);
    cv::putText(image, label, {kLeft - 8 - 8 * static_cast<int>(label.size()), py + 4}, font, 0.42, axis, 1,
                cv::LINE_AA);
  }
  cv::rectangle(image, {kLeft, kTop}, {spec.width - kRight, spec.height - kBottom}, axis, 1);
  for (const PlotSeries& s : spec.series) {
    const cv::Scalar colour(s.rgb[2], s.rgb[1], s.rgb[0]);
    std::vector<cv::Point> points;
    for (size_t i = 0; i < s.x.size() && i < s.y.size(); ++i) {
      points.emplace_back(static_cast<int>(std::lround(f.PixelX(s.x[i]) * 4)),
                          static_cast<int>(std::lround(f.PixelY(s.y[i]) * 4)));
    }
    const auto colour_at = [&](size_t i) {
      if (i >= s.colours.size()) return colour;
      return cv::Scalar(s.colours[i][2], s.colours[i][1], s.colours[i][0]);
    };
    if (s.markers) {
      for (size_t i = 0; i < points.size(); ++i)
        cv::circle(image, points[i], 10, colour_at(i), cv::FILLED, cv::LINE_AA, 2);
    } else if (s.dashed) {
      for (size_t i = 1; i < points.size(); i += 2)
        cv::line(image, points[i - 1], points[i], colour_at(i), 2, cv::LINE_AA, 2);
    } else if (!s.colours.empty()) {
      for (size_t i = 1; i < points.size(); ++i)
        cv::line(image, points[i - 1], points[i], colour_at(i), 2, cv::LINE_AA, 2);
    } else if (points.size() > 1) {
      cv::polylines(image, points, false, colour, 2, cv::LINE_AA, 2);
    }
    if (s.mark_start && !points.empty()) cv::circle(image, points.front(), 20, colour, cv::FILLED, cv::LINE_AA, 2);
  }
  cv::putText(image, spec.title, {kLeft, kTop - 18}, font, 0.6, cv::Scalar(20, 20, 20), 1, cv::LINE_AA);
  cv::putText(image, spec.x_label, {spec.width / 2 - 4 * static_cast<int>(spec.x_label.size()), spec.height - 20}, font,
              0.5, axis, 1, cv::LINE_AA);
  cv::Mat y_label(24, 8 * static_cast<int>(spec.y_label.size()) + 10, CV_8UC3, cv::Scalar(255, 255, 255));
  cv::putText(y_label, spec.y_label, {2, 17}, font, 0.5, axis, 1, cv::LINE_AA);
  cv::rotate(y_label, y_label, cv::ROTATE_90_COUNTERCLOCKWISE);
  const int ly = std::max(0, spec.height / 2 - y_label.rows / 2);
  if (ly + y_label.rows <= image.rows && y_label.cols + 6 <= kLeft)
    y_label.copyTo(image(cv::Rect(6, ly, y_label.cols, y_label.rows)));
  int legend_y = kTop + 22;
  for (const PlotSeries& s : spec.series) {
    if (s.label.empty()) continue;
    const cv::Scalar colour(s.rgb[2], s.rgb[1], s.rgb[0]);
    const int x0 = spec.width - kRight - 220;
    if (s.markers)
      cv::circle(image, {x0 + 15, legend_y - 5}, 3, colour, cv::FILLED, cv::LINE_AA);
    else
      cv::line(image, {x0, legend_y - 5}, {x0 + 30, legend_y - 5}, colour, 2, cv::LINE_AA);
    cv::putText(image, s.label, {x0 + 38, legend_y}, font, 0.45, cv::Scalar(20, 20, 20), 1, cv::LINE_AA);
    legend_y += 20;
  }
  return image;
}

}  // namespace

PlotSeries Series(std::string label, std::array<int, 3> rgb) {
  PlotSeries s;
  s.label = std::move(label);
  s.rgb = rgb;
  return s;
}

std::string EscapeMarkup(const std::string& text) {
  std::string out;
  for (char c : text) {
    if (c == '<')
      out += "&lt;";
    else if (c == '>')
      out += "&gt;";
    else if (c == '&')
      out += "&amp;";
    else if (c == '"')
      out += "&quot;";
    else
      out += c;
  }
  return out;
}

std::array<int, 3> ScaleColour(double value) {
  const double v = std::isfinite(value) ? std::clamp(value, 0.0, 1.0) : 1.0;
  // Blue (49, 54, 149) -> yellow (254, 224, 144) -> red (165, 0, 38).
  const std::array<double, 3> lo = {49, 54, 149}, mid = {254, 224, 144}, hi = {165, 0, 38};
  std::array<int, 3> rgb{};
  for (int c = 0; c < 3; ++c) {
    const double x = v < 0.5 ? lo[c] + (mid[c] - lo[c]) * v * 2 : mid[c] + (hi[c] - mid[c]) * (v - 0.5) * 2;
    rgb[c] = static_cast<int>(std::lround(x));
  }
  return rgb;
}

std::vector<double> NiceTicks(double lo, double hi, int target) {
  if (!(hi > lo)) return {lo};
  const double raw = (hi - lo) / std::max(1, target);
  const double magnitude = std::pow(10.0, std::floor(std::log10(raw)));
  double step = magnitude;
  for (double m : {1.0, 2.0, 5.0, 10.0}) {
    step = m * magnitude;
    if (step >= raw) break;
  }
  std::vector<double> ticks;
  for (double t = std::ceil(lo / step) * step; t <= hi + 1e-9 * step; t += step) ticks.push_back(t);
  return ticks;
}

std::string RenderSvg(const PlotSpec& spec) {
  const Frame f = ComputeFrame(spec);
  std::ostringstream svg;
  svg << std::fixed << std::setprecision(2);
  svg << "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" << spec.width << "\" height=\"" << spec.height
      << "\" viewBox=\"0 0 " << spec.width << ' ' << spec.height << "\" font-family=\"sans-serif\">\n"
      << "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n";
  const std::vector<double> xt = NiceTicks(f.x_lo, f.x_hi), yt = NiceTicks(f.y_lo, f.y_hi);
  const double xstep = xt.size() > 1 ? xt[1] - xt[0] : 1, ystep = yt.size() > 1 ? yt[1] - yt[0] : 1;
  for (double x : xt) {
    svg << "<line x1=\"" << f.PixelX(x) << "\" y1=\"" << kTop << "\" x2=\"" << f.PixelX(x) << "\" y2=\""
        << spec.height - kBottom << "\" stroke=\"#e1e1e1\"/>\n"
        << "<text x=\"" << f.PixelX(x) << "\" y=\"" << spec.height - kBottom + 18
        << "\" font-size=\"12\" text-anchor=\"middle\" fill=\"#3c3c3c\">" << TickLabel(x, xstep) << "</text>\n";
  }
  for (double y : yt) {
    svg << "<line x1=\"" << kLeft << "\" y1=\"" << f.PixelY(y) << "\" x2=\"" << spec.width - kRight << "\" y2=\""
        << f.PixelY(y) << "\" stroke=\"#e1e1e1\"/>\n"
        << "<text x=\"" << kLeft - 8 << "\" y=\"" << f.PixelY(y) + 4
        << "\" font-size=\"12\" text-anchor=\"end\" fill=\"#3c3c3c\">" << TickLabel(y, ystep) << "</text>\n";
  }
  svg << "<rect x=\"" << kLeft << "\" y=\"" << kTop << "\" width=\"" << spec.width - kLeft - kRight << "\" height=\""
      << spec.height - kTop - kBottom << "\" fill=\"none\" stroke=\"#3c3c3c\"/>\n";
  svg << "<clipPath id=\"plot\"><rect x=\"" << kLeft << "\" y=\"" << kTop << "\" width=\""
      << spec.width - kLeft - kRight << "\" height=\"" << spec.height - kTop - kBottom << "\"/></clipPath>\n";
  for (const PlotSeries& s : spec.series) {
    const size_t n = std::min(s.x.size(), s.y.size());
    const auto colour_at = [&](size_t i) { return Rgb(i < s.colours.size() ? s.colours[i] : s.rgb); };
    const auto finite = [&](size_t i) { return std::isfinite(s.x[i]) && std::isfinite(s.y[i]); };
    if (s.markers) {
      svg << "<g clip-path=\"url(#plot)\">";
      for (size_t i = 0; i < n; ++i) {
        if (!finite(i)) continue;
        svg << "<circle cx=\"" << f.PixelX(s.x[i]) << "\" cy=\"" << f.PixelY(s.y[i]) << "\" r=\"3.5\" fill=\""
            << colour_at(i) << "\"/>";
      }
      svg << "</g>\n";
    } else if (!s.colours.empty()) {
      svg << "<g clip-path=\"url(#plot)\" stroke-width=\"2.5\" stroke-linecap=\"round\">";
      for (size_t i = 1; i < n; ++i) {
        if (!finite(i - 1) || !finite(i)) continue;
        svg << "<line x1=\"" << f.PixelX(s.x[i - 1]) << "\" y1=\"" << f.PixelY(s.y[i - 1]) << "\" x2=\""
            << f.PixelX(s.x[i]) << "\" y2=\"" << f.PixelY(s.y[i]) << "\" stroke=\"" << colour_at(i) << "\"/>";
      }
      svg << "</g>\n";
    } else {
      svg << "<polyline clip-path=\"url(#plot)\" fill=\"none\" stroke=\"" << Rgb(s.rgb) << "\" stroke-width=\"2\""
          << (s.dashed ? " stroke-dasharray=\"6 4\"" : "") << " points=\"";
      for (size_t i = 0; i < n; ++i) {
        if (finite(i)) svg << f.PixelX(s.x[i]) << ',' << f.PixelY(s.y[i]) << ' ';
      }
      svg << "\"/>\n";
    }
    if (s.mark_start && !s.x.empty()) {
      svg << "<circle cx=\"" << f.PixelX(s.x[0]) << "\" cy=\"" << f.PixelY(s.y[0]) << "\" r=\"5\" fill=\"" << Rgb(s.rgb)
          << "\"/>\n";
    }
  }
  svg << "<text x=\"" << kLeft << "\" y=\"" << kTop - 18 << "\" font-size=\"16\">" << EscapeMarkup(spec.title)
      << "</text>\n"
      << "<text x=\"" << spec.width / 2 << "\" y=\"" << spec.height - 18
      << "\" font-size=\"13\" text-anchor=\"middle\">" << EscapeMarkup(spec.x_label) << "</text>\n"
      << "<text transform=\"translate(20," << spec.height / 2
      << ") rotate(-90)\" font-size=\"13\" text-anchor=\"middle\">" << EscapeMarkup(spec.y_label) << "</text>\n";
  int legend_y = kTop + 22;
  for (const PlotSeries& s : spec.series) {
    if (s.label.empty()) continue;
    const int x0 = spec.width - kRight - 220;
    if (s.markers) {
      svg << "<circle cx=\"" << x0 + 15 << "\" cy=\"" << legend_y - 5 << "\" r=\"3\" fill=\"" << Rgb(s.rgb)
          << "\"/>\n<text x=\"" << x0 + 38 << "\" y=\"" << legend_y << "\" font-size=\"13\">" << EscapeMarkup(s.label)
          << "</text>\n";
      legend_y += 20;
      continue;
    }
    svg << "<line x1=\"" << x0 << "\" y1=\"" << legend_y - 5 << "\" x2=\"" << x0 + 30 << "\" y2=\"" << legend_y - 5
        << "\" stroke=\"" << Rgb(s.rgb) << "\" stroke-width=\"2\"" << (s.dashed ? " stroke-dasharray=\"6 4\"" : "")
        << "/>\n<text x=\"" << x0 + 38 << "\" y=\"" << legend_y << "\" font-size=\"13\">" << EscapeMarkup(s.label)
        << "</text>\n";
    legend_y += 20;
  }
  svg << "</svg>\n";
  return svg.str();
}

void WritePlot(const PlotSpec& spec, const std::string& path_stem) {
  WriteFileAtomically(path_stem + ".svg", RenderSvg(spec));
  std::vector<uchar> png;
  D3VO_CHECK_AS(IoError, cv::imencode(".png", RenderPng(spec), png), "cannot encode plot " << path_stem << ".png");
  WriteFileAtomically(path_stem + ".png", std::string(png.begin(), png.end()));
}

}  // namespace d3vo
