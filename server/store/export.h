// Exports of the study database (spec server-and-study §4.9): steps.csv in the overcooked_ai
// human-data column schema (plus the project's extras and the cleaned columns, unless
// --strict-schema), trials.jsonl in the shape of data/human/*.jsonl (so `goat import-human-data`
// reads the study's own data back), trials.csv, participants.csv, answers.csv and, only when
// asked, bonus.csv with Prolific ids.
#pragma once

#include <string>
#include <vector>

#include "server/store/sqlite.h"

namespace goat::server::store {

struct ExportOptions {
  std::string study;                 // study id
  std::string out_dir;
  bool csv = true, jsonl = true;
  bool strict_schema = false;        // steps.csv: only the 14 standard columns
  bool include_prolific_ids = false; // bonus.csv
  bool include_test = false;         // test participants (left out by default)
  bool include_incomplete = false;   // interrupted trials (left out by default)
};

struct ExportSummary {
  int participants = 0;
  int trials = 0;
  int steps = 0;
  std::vector<std::string> files;
};

ExportSummary ExportStudy(Db& db, const ExportOptions& o);

// One CSV cell: quoted (with doubled quotes) when it holds a comma, semicolon, quote, tab or line
// break, so it stays one cell in readers that split at either separator.
std::string CsvField(const std::string& s);
// A participant's free text made inert for spreadsheets: a ' before every formula start (= + - @)
// at the start of the value or after a comma, semicolon, tab or line break (where a reader that
// splits there would start a cell), and before a leading tab or carriage return.
std::string InertText(const std::string& s);

// The 14 standard columns of overcooked_ai's human data, in order.
const std::vector<std::string>& StandardStepColumns();

}  // namespace goat::server::store
