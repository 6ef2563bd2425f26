#pragma once
// The campaign's results table: one row per member, in campaign order, with its inputs, its
// results and their errors, and its status. Stored in the table file as
//   /campaign/table        rows x columns of numbers (NaN where a member has no value)
//   /campaign@columns      the column names, comma-separated; @column_units likewise
//   /campaign/name, label, file, stop_reason, message   one string per row
//   /campaign@...          campaign name, key, file, shard, counts
// so that h5py needs nothing but the names (plots/paper_figures.py reads it so).
#include <string>
#include <utility>
#include <vector>

namespace segforce {

enum MemberStatus : int {
  kMemberFinished = 0,  // its file is complete and matches the member
  kMemberFailed = 1,    // its run failed (message); retried by the next `segforce campaign`
  kMemberPending = 2,   // not run yet (or in another shard)
};
const char* member_status_text(int status);

// Column names and units, in table order.
const std::vector<std::pair<std::string, std::string>>& results_columns();

struct ResultsTable {
  std::string campaign_name, campaign_key, campaign_file, shard = "1/1", description, figures;
  std::vector<std::string> columns;       // names (results_columns() for tables written now)
  std::vector<std::vector<double>> rows;  // rows[i][column]
  std::vector<std::string> name, label, file, stop_reason, message;

  std::size_t column(const std::string& c) const;  // throws std::out_of_range naming it
  double at(std::size_t row, const std::string& c) const { return rows[row][column(c)]; }
  double& at(std::size_t row, const std::string& c) { return rows[row][column(c)]; }
  // A table of n pending rows (NaN values) with the current columns.
  static ResultsTable pending(std::size_t n);
  std::size_t count(int status) const;
};

void write_results_table(const ResultsTable& t, const std::string& path);
ResultsTable read_results_table(const std::string& path);  // throws IoError

// Union of tables of one campaign (same key and row count): per row the finished entry wins,
// then a failed one. Two finished entries that differ are reported in `conflicts` (the first wins).
ResultsTable merge_results_tables(const std::vector<ResultsTable>& parts, std::vector<std::string>* conflicts = nullptr);

}  // namespace segforce
