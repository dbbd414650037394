// What the options' Check() functions said each key must be, as they ran: the options reference
// lists it beside each default (`d3vo CMD --print-options`, tools/command.h).
#pragma once

#include <map>
#include <string>

namespace d3vo {

// Key path ("vo.photometric.huber") -> what CheckOption / CheckRange / CheckOneOf require of it ("in
// [0, 10]", "one of a|b"; several joined by "; "), for every check that ran in this thread so far.
const std::map<std::string, std::string>& CheckedConstraints();

}  // namespace d3vo
