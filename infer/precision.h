// The networks' arithmetic on the CPU (DepthModel::SetPrecision), as an option's enum: torch-free
// and header-only, so that the options of `infer`, `eval-depth` and `vo` name it without the model.
#pragma once

#include <array>

#include "common/config.h"

namespace d3vo {

enum class Precision { kFloat, kBf16 };
constexpr std::array<EnumChoice<Precision>, 2> EnumChoices(Precision) {
  return {{{Precision::kFloat, "float"}, {Precision::kBf16, "bf16"}}};
}

}  // namespace d3vo
