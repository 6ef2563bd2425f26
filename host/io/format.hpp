#pragma once
// printf-style formatting into a std::string (for report lines and messages).
#include <string>

namespace segforce {

#if defined(__GNUC__)
__attribute__((format(printf, 1, 2)))
#endif
std::string format(const char* fmt, ...);

}  // namespace segforce
