#pragma once
// Campaign files: a base intruder case plus sweeps, expanded into members (docs/campaigns.md).
//
//   [campaign]            name, output (the results table), member_dir, figures
//   [[sweep]]             one block per family of runs: a label, optionally tethered = false,
//                         and lists or ranges of the
//                         swept quantities; a block is the Cartesian product of its lists and the
//                         campaign is the union of its blocks (a member in several blocks is run
//                         once and carries all their labels)
//   [run], [bed], ...     the base case: every field of an intruder case (docs/case-format.md)
//
// A member is an ordinary intruder case: the base with the member's values written into its
// fields, read and validated by read_intruder_case like any case file.
#include "host/case/reader.hpp"
#include "host/run/intruder.hpp"

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace segforce {

// The swept quantities: symbol in the campaign file -> the case field it sets.
struct SweepVariable {
  const char* symbol;  // as in the paper: R, R_rho, ...
  const char* table;   // case table
  const char* key;     // case field (empty: derived, see rho_i)
  const char* unit;
  bool integer;
};
const std::vector<SweepVariable>& sweep_variables();

struct CampaignMember {
  std::size_t index = 0;            // position in the campaign (0-based), stable under sharding
  std::vector<std::size_t> groups;  // the [[sweep]] blocks it belongs to (0-based)
  std::string label;                // their labels, joined by " | "
  std::string name;                 // m0007-R2-Rrho1-...: unique, safe as a file name
  std::map<std::string, double> values;  // every sweep symbol -> its value for this member
  std::string case_text;            // the member's case (TOML)
  std::string key;                  // hash of the member's resolved case: a finished file matches it
  std::string file;                 // the member's own output file
};

struct Campaign {
  std::string path, name, output, member_dir, description;
  std::vector<std::string> figures;     // paper figures drawn from its table (plots/paper_figures.py)
  std::vector<std::string> labels;      // label of each [[sweep]] block
  std::vector<CampaignMember> members;  // in campaign order
  std::string key;                      // hash over all members' keys: tables of one campaign share it
};

// Reads, validates and expands a campaign file. Errors are CaseError naming the file, the block
// and the field; a member whose case is invalid is named with its values.
Campaign read_campaign(const std::string& path);
Campaign read_campaign_text(const std::string& text, const std::string& name);

// The member's case, read and validated (its output already set to the member's file).
IntruderCase member_case(const CampaignMember& m, CaseReader& reader_out);

// --shard K/N: the members with index % N == K - 1 (round robin, so every shard gets every kind).
struct Shard {
  int k = 1, n = 1;
  bool whole() const { return n == 1; }
  bool holds(std::size_t index) const { return static_cast<int>(index % static_cast<std::size_t>(n)) == k - 1; }
};
Shard parse_shard(const std::string& text);  // "K/N", 1 <= K <= N; throws CaseError

// 64-bit FNV-1a of a text, as 16 hex digits.
std::string text_hash(const std::string& text);

}  // namespace segforce
