// A study's configuration (spec server-and-study §4, §5.6): one JSON file in studies/, parsed
// strictly — unknown keys, wrong types and out-of-range values are errors naming the key.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace goat::server::study {

// A question of the background, post-round or final pages, or of the comprehension quiz.
struct Question {
  std::string id;
  enum class Type { kChoice, kLikert, kNumber, kText } type = Type::kChoice;
  std::string text;
  std::vector<std::string> choices;  // kChoice; kLikert: the scale's labels (5 by default)
  double min = 0, max = 0;           // kNumber
  int max_chars = 500;               // kText (at most 500)
  bool required = true;
  // An instructed-response attention item: the answer it asks for (a choice).
  std::optional<std::string> attention_expect;
  // Quiz items: the right answer, and the instruction page shown again after a wrong one.
  std::optional<std::string> correct;
  int instruction_page = 0;
};

struct InstructionPage {
  std::string title;
  std::string text;   // plain text, paragraphs separated by blank lines
  std::string image;  // a file in the instruction images folder, "" for none
};

struct LayoutQuota {
  std::string name;
  int quota = 0;
  std::optional<bool> old_dynamics;  // default: the layout file's
};

// A partner type: one agent name per seed, per layout ("goat:{layout}:seed{k}" patterns are
// expanded when the file is read).
struct AgentType {
  std::string type;   // "goat", "fcp", … (admin and exports only; never shown to participants)
  std::string label;  // for the admin view
  std::vector<int> seeds;
  std::map<std::string, std::vector<std::string>> agents;  // layout → one agent name per seed
};

struct StudyConfig {
  std::string id;     // in the public link: /study/<id>
  std::string title;  // shown to participants
  std::string source; // the file it was read from
  struct Prolific {
    std::string study_id;  // "" : STUDY_ID is not checked
    std::map<std::string, std::string> codes;  // outcome → completion code
    std::string redirect_base = "https://app.prolific.com/submissions/complete?cc=";
  } prolific;
  std::string consent;  // the consent text (Markdown), from the file or `consent_file`
  std::vector<InstructionPage> instructions;
  std::vector<Question> quiz;
  int quiz_attempts = 2;
  std::vector<Question> background_questions, post_round_questions, final_questions;
  struct Attention {
    double engagement_threshold = 0.25;  // button presses per step below which a round is idle
    std::string on_fail = "exclude";      // exclude | keep
  } attention;
  std::vector<LayoutQuota> layouts;
  std::vector<AgentType> agents;
  std::string design = "one_layout_per_participant";  // | both_layouts
  struct Practice {
    std::string layout = "cramped_room";
    std::string partner = "stay";
    int steps = 200;
    bool repeat_if_no_soup = true;
  };
  std::optional<Practice> practice;
  int round_steps = 400;
  int tick_ms = 150;
  int countdown_ms = 3000;
  std::string order = "latin_square";  // | least_used_position | random
  std::string seat = "balanced";       // | random | fixed
  int fixed_seat = 0;                  // seat "fixed": the human's seat
  std::string seed = "balanced";       // | uniform
  std::string action_selection = "sample";  // | argmax
  int queue_capacity = 2;
  bool hold_to_repeat = true;
  int disconnect_grace_s = 30;
  std::string on_interrupt = "restart_round";  // | skip | end_study
  bool pause_on_hidden = false;
  int time_limit_min = 45;
  int inactivity_min = 10;
  uint64_t seed_base = 0;

  // Main rounds per participant: one per agent type (per layout for both_layouts).
  int main_rounds() const;
  const AgentType* FindType(const std::string& type) const;
};

// Throws InputError naming the file and the key.
StudyConfig ParseStudyConfig(const std::string& text, const std::string& source,
                             const std::string& base_dir = "");
StudyConfig LoadStudyConfig(const std::string& path);
// `goat study validate`: every agent can be built, each checkpoint belongs to its layout (and its
// dynamics match the study's), instruction images exist. Returns the problems (empty: valid).
std::vector<std::string> ValidateStudy(const StudyConfig& c, const std::string& images_dir);

}  // namespace goat::server::study
