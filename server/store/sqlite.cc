#include "server/store/sqlite.h"

#include <sqlite3.h>

namespace goat::server::store {

Db::Db(const std::string& path, bool read_only) {
  const int flags = read_only ? SQLITE_OPEN_READONLY : (SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE);
  if (sqlite3_open_v2(path.c_str(), &db_, flags | SQLITE_OPEN_NOMUTEX, nullptr) != SQLITE_OK) {
    std::string msg = db_ ? sqlite3_errmsg(db_) : "out of memory";
    sqlite3_close(db_);
    db_ = nullptr;
    throw DbError("cannot open database " + path + ": " + msg);
  }
  sqlite3_busy_timeout(db_, 10000);
  if (!read_only) {
    Exec("PRAGMA journal_mode=WAL");
    Exec("PRAGMA synchronous=FULL");
  }
  Exec("PRAGMA foreign_keys=ON");
}

Db::~Db() { sqlite3_close_v2(db_); }

void Db::set_busy_timeout(int ms) { sqlite3_busy_timeout(db_, ms); }

bool DbError::transient() const {
  return code_ == SQLITE_BUSY || code_ == SQLITE_LOCKED || code_ == SQLITE_FULL || code_ == SQLITE_IOERR ||
         code_ == SQLITE_PROTOCOL;
}

void Db::Exec(const std::string& sql) {
  char* err = nullptr;
  if (sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &err) != SQLITE_OK) {
    std::string msg = err ? err : sqlite3_errmsg(db_);
    sqlite3_free(err);
    throw DbError("SQL failed (" + sql.substr(0, 60) + "): " + msg, sqlite3_errcode(db_) & 0xff);
  }
}

int64_t Db::changes() const { return sqlite3_changes(db_); }

Stmt::Stmt(Db& db, std::string_view sql) : db_(db), sql_(sql) {
  if (sqlite3_prepare_v2(db.raw(), sql_.c_str(), static_cast<int>(sql_.size()), &st_, nullptr) != SQLITE_OK)
    throw DbError("SQL prepare failed (" + sql_.substr(0, 60) + "): " + sqlite3_errmsg(db.raw()),
                  sqlite3_errcode(db.raw()) & 0xff);
}

Stmt::~Stmt() { sqlite3_finalize(st_); }

namespace {
void Check(int rc, Db& db, const std::string& sql) {
  if (rc != SQLITE_OK) throw DbError("SQL bind failed (" + sql.substr(0, 60) + "): " + sqlite3_errmsg(db.raw()));
}
}  // namespace

Stmt& Stmt::Bind(int i, int64_t v) {
  Check(sqlite3_bind_int64(st_, i, v), db_, sql_);
  return *this;
}
Stmt& Stmt::Bind(int i, double v) {
  Check(sqlite3_bind_double(st_, i, v), db_, sql_);
  return *this;
}
Stmt& Stmt::Bind(int i, std::string_view v) {
  Check(sqlite3_bind_text(st_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT), db_, sql_);
  return *this;
}
Stmt& Stmt::BindNull(int i) {
  Check(sqlite3_bind_null(st_, i), db_, sql_);
  return *this;
}

bool Stmt::Step() {
  const int rc = sqlite3_step(st_);
  if (rc == SQLITE_ROW) return true;
  if (rc == SQLITE_DONE) return false;
  throw DbError("SQL failed (" + sql_.substr(0, 60) + "): " + sqlite3_errmsg(db_.raw()), rc & 0xff);
}

void Stmt::Run() {
  while (Step()) {
  }
  Reset();
}

void Stmt::Reset() {
  sqlite3_reset(st_);
  sqlite3_clear_bindings(st_);
}

int64_t Stmt::Int(int col) const { return sqlite3_column_int64(st_, col); }
double Stmt::Real(int col) const { return sqlite3_column_double(st_, col); }
std::string Stmt::Text(int col) const {
  const auto* p = reinterpret_cast<const char*>(sqlite3_column_text(st_, col));
  return p ? std::string(p, static_cast<size_t>(sqlite3_column_bytes(st_, col))) : std::string();
}
bool Stmt::IsNull(int col) const { return sqlite3_column_type(st_, col) == SQLITE_NULL; }

}  // namespace goat::server::store
