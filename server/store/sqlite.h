// A thin RAII layer over the SQLite C API (Debian libsqlite3-dev): a connection, prepared
// statements with typed binds and columns, and errors as exceptions naming the statement.
#pragma once

#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>

struct sqlite3;
struct sqlite3_stmt;

namespace goat::server::store {

class DbError : public std::runtime_error {
 public:
  explicit DbError(const std::string& what, int code = 0) : std::runtime_error(what), code_(code) {}
  int code() const { return code_; }  // SQLite's primary result code (0: not SQLite's)
  // A failure that may pass (the database busy or locked elsewhere, the disk full, an I/O error):
  // worth trying again.
  bool transient() const;

 private:
  int code_;
};

class Db {
 public:
  // Opens (creating) the database file; WAL journal, synchronous=FULL, foreign keys on, busy
  // timeout 10 s.
  explicit Db(const std::string& path, bool read_only = false);
  ~Db();
  Db(const Db&) = delete;
  Db& operator=(const Db&) = delete;
  void Exec(const std::string& sql);
  void set_busy_timeout(int ms);
  sqlite3* raw() const { return db_; }
  int64_t changes() const;

 private:
  sqlite3* db_ = nullptr;
};

class Stmt {
 public:
  Stmt(Db& db, std::string_view sql);
  ~Stmt();
  Stmt(const Stmt&) = delete;
  Stmt& operator=(const Stmt&) = delete;
  // Binds by 1-based index; chainable.
  Stmt& Bind(int i, int64_t v);
  Stmt& Bind(int i, int v) { return Bind(i, static_cast<int64_t>(v)); }
  Stmt& Bind(int i, double v);
  Stmt& Bind(int i, std::string_view v);
  Stmt& Bind(int i, const std::string& v) { return Bind(i, std::string_view(v)); }
  Stmt& Bind(int i, const char* v) { return Bind(i, std::string_view(v)); }
  Stmt& BindNull(int i);
  Stmt& Bind(int i, const std::optional<std::string>& v) { return v ? Bind(i, *v) : BindNull(i); }
  // Steps once: true while a row is available.
  bool Step();
  // Runs a statement that returns no rows.
  void Run();
  void Reset();
  int64_t Int(int col) const;
  double Real(int col) const;
  std::string Text(int col) const;
  bool IsNull(int col) const;

 private:
  Db& db_;
  sqlite3_stmt* st_ = nullptr;
  std::string sql_;
};

}  // namespace goat::server::store
