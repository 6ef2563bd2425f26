// Input hardening: thousands of malformed case files, made from the shipped ones (cases/*.toml)
// by truncation, byte mutations, dropped and repeated lines, extreme and wrongly typed values,
// swapped keys, unknown tables, deep nesting and plain noise, are fed to the parser and to every
// case reader the command line would call (settle, shear, intruder, rheology). Each must either
// be accepted or refused with a CaseError that names the file and either the TOML syntax problem
// or the field / table at fault; any other exception, or a crash, fails the test. A fixed seed
// makes every input reproducible; the first failing inputs are printed. About a second of CPU.
#include "host/case/reader.hpp"
#include "host/run/intruder.hpp"
#include "host/run/rheology.hpp"
#include "host/run/settle.hpp"
#include "host/run/shear.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

namespace segforce {
namespace {

namespace fs = std::filesystem;

// What `segforce rheology` (a case with [rheology]) or `segforce run` does with a case text
// before any computation.
void read_like_the_command_line(const std::string& text) {
  CaseReader r = CaseReader::from_string(text, "fuzz.toml");
  if (r.has_table("rheology")) read_rheology_case(r, text);
  else if (r.has_table("intruder")) read_intruder_case(r);
  else if (r.has_table("shear")) read_shear_case(r);
  else read_settle_case(r);
}

std::vector<std::string> lines_of(const std::string& text) {
  std::vector<std::string> out;
  std::istringstream in(text);
  for (std::string l; std::getline(in, l);) out.push_back(l);
  return out;
}
std::string join(const std::vector<std::string>& lines) {
  std::string s;
  for (const auto& l : lines) s += l + "\n";
  return s;
}

class Mutator {
 public:
  Mutator(std::vector<std::string> seeds, unsigned seed) : seeds_(std::move(seeds)), rng_(seed) {}

  std::string next() {
    const std::string& base = seeds_[pick(seeds_.size())];
    std::string s = base;
    switch (pick(11)) {
      case 0:  // truncated anywhere
        return s.substr(0, pick(s.size() + 1));
      case 1: {  // a few bytes replaced by TOML-significant or invalid ones
        static const std::string alphabet = "[]{}=\"'#\n.,-+0123456789eE_:tTfF \t\\\x01\xff\xc3";
        for (std::size_t k = 0, n = 1 + pick(6); k < n && !s.empty(); ++k) s[pick(s.size())] = alphabet[pick(alphabet.size())];
        return s;
      }
      case 2: {  // a line dropped
        auto l = lines_of(s);
        if (!l.empty()) l.erase(l.begin() + static_cast<long>(pick(l.size())));
        return join(l);
      }
      case 3: {  // a line repeated (duplicate keys or tables)
        auto l = lines_of(s);
        if (!l.empty()) l.insert(l.begin() + static_cast<long>(pick(l.size())), l[pick(l.size())]);
        return join(l);
      }
      case 4:
      case 5: {  // a value replaced by an extreme or wrongly typed one
        static const std::vector<std::string> values = {
            "1e308", "-1e308", "nan", "+inf", "-inf", "0", "-0", "0.0", "9223372036854775807", "-9223372036854775808",
            "99999999999999999999", "1e-320", "\"text\"", "\"\"", "true", "false", "[1, 2]", "[]", "{a = 1}",
            "1979-05-27T07:32:00Z", "07:32:00", "0x10", "0o7", "0b1", "1_000", "-1", "1e9", "2.5", "[\"a\", 1]",
            "[[1], [2]]", "'lit'", "\"\"\"multi\nline\"\"\""};
        auto l = lines_of(s);
        for (std::size_t k = 0, n = 1 + pick(3); k < n && !l.empty(); ++k) {
          std::string& line = l[pick(l.size())];
          const auto eq = line.find('=');
          if (eq != std::string::npos) line = line.substr(0, eq + 1) + " " + values[pick(values.size())];
        }
        return join(l);
      }
      case 6: {  // a key renamed (unknown field) or moved to another table
        static const std::vector<std::string> keys = {
            "d", "pressure", "gammadot", "size_ratio", "seed", "height", "length", "snapshot_interval", "contacts",
            "checkpoint", "pressures", "shear_rates", "bogus", "name", "output", "x.y", "\"quoted key\""};
        auto l = lines_of(s);
        if (!l.empty()) {
          std::string& line = l[pick(l.size())];
          const auto eq = line.find('=');
          if (eq != std::string::npos) line = keys[pick(keys.size())] + " " + line.substr(eq);
        }
        return join(l);
      }
      case 7: {  // a table header inserted or changed
        static const std::vector<std::string> tables = {"[run]", "[bed]", "[shear]", "[intruder]", "[rheology]",
                                                        "[output]", "[numerics]", "[material]", "[gravity]",
                                                        "[unknown]", "[[bed]]", "[bed.sub]", "[]", "["};
        auto l = lines_of(s);
        l.insert(l.begin() + static_cast<long>(pick(l.size() + 1)), tables[pick(tables.size())]);
        return join(l);
      }
      case 8: {  // two cases spliced
        auto a = lines_of(s), b = lines_of(seeds_[pick(seeds_.size())]);
        a.resize(pick(a.size() + 1));
        b.erase(b.begin(), b.begin() + static_cast<long>(pick(b.size() + 1)));
        a.insert(a.end(), b.begin(), b.end());
        return join(a);
      }
      case 9: {  // noise
        std::string noise(pick(400), ' ');
        for (char& ch : noise) ch = static_cast<char>(pick(256));
        return pick(2) ? noise : s.substr(0, pick(s.size() + 1)) + noise;
      }
      default: {  // deep nesting of arrays or inline tables (the parser's recursion)
        const std::size_t depth = 10 + pick(100000);
        std::string v = pick(2) ? std::string(depth, '[') + std::string(depth, ']') : "";
        if (v.empty()) {
          for (std::size_t k = 0; k < depth; ++k) v += "{a=";
          v += "1" + std::string(depth, '}');
        }
        return s + "\n[bed]\ndeep = " + v + "\n";
      }
    }
  }

 private:
  std::size_t pick(std::size_t n) { return n == 0 ? 0 : std::uniform_int_distribution<std::size_t>(0, n - 1)(rng_); }
  std::vector<std::string> seeds_;
  std::mt19937_64 rng_;
};

TEST(CaseFuzz, MalformedCaseFilesAreRefusedCleanly) {
  std::vector<std::string> seeds;
  for (const auto& entry : fs::directory_iterator(fs::path(SEGFORCE_SOURCE_DIR) / "cases")) {
    if (entry.path().extension() != ".toml") continue;
    std::ifstream in(entry.path());
    std::stringstream s;
    s << in.rdbuf();
    seeds.push_back(s.str());
  }
  ASSERT_GE(seeds.size(), 5u);
  // The shipped cases themselves are accepted.
  for (const auto& s : seeds) EXPECT_NO_THROW(read_like_the_command_line(s)) << s;

  Mutator mutate(seeds, 20240611);
  constexpr int kInputs = 4000;
  int refused = 0, accepted = 0, bad = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (int k = 0; k < kInputs; ++k) {
    const std::string text = mutate.next();
    try {
      read_like_the_command_line(text);
      ++accepted;
    } catch (const CaseError& e) {
      ++refused;
      const std::string msg = e.what();
      const bool names_it = msg.find("not a valid TOML") != std::string::npos || msg.find("field") != std::string::npos ||
                            msg.find("table") != std::string::npos || msg.find("not a case file") != std::string::npos;
      if (msg.rfind("fuzz.toml", 0) != 0 || !names_it) {
        if (++bad <= 5) ADD_FAILURE() << "input " << k << ": unhelpful message: " << msg << "\n--- input:\n" << text.substr(0, 2000);
      }
    } catch (const std::exception& e) {
      if (++bad <= 5)
        ADD_FAILURE() << "input " << k << ": " << typeid(e).name() << ": " << e.what() << "\n--- input:\n" << text.substr(0, 2000);
    }
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("[fuzz] %d inputs in %.2f s: %d refused with a CaseError, %d accepted, %d bad\n", kInputs, seconds,
              refused, accepted, bad);
  EXPECT_EQ(bad, 0);
  EXPECT_GT(refused, kInputs / 2);
  EXPECT_LT(seconds, 60);
}

}  // namespace
}  // namespace segforce
