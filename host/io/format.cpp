#include "host/io/format.hpp"

#include <cstdarg>
#include <cstdio>
#include <vector>

namespace segforce {

std::string format(const char* fmt, ...) {
  va_list ap;
  va_start(ap, fmt);
  va_list again;
  va_copy(again, ap);
  const int n = std::vsnprintf(nullptr, 0, fmt, ap);
  va_end(ap);
  std::vector<char> buf(n > 0 ? n + 1 : 1, '\0');
  if (n > 0) std::vsnprintf(buf.data(), buf.size(), fmt, again);
  va_end(again);
  return buf.data();
}

}  // namespace segforce
