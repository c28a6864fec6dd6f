// HTTP without sockets: the request a route sees, the response it gives, and the route table the
// network layer dispatches through (server/net owns the sockets; server/study and others add
// routes without server/net knowing them).
#pragma once

#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace goat::server {

struct HttpRequest {
  std::string method;  // "GET", "HEAD" (dispatched to GET routes), "POST"
  std::string path;    // the target without its query
  std::string query;   // the raw query string (after '?', possibly empty)
  std::map<std::string, std::string> params;   // the route pattern's {name} segments, "*": the rest
  std::map<std::string, std::string> headers;  // lower-case names
  std::string body;
  std::string address;  // the client's address
  std::string header(const std::string& lower_name) const {
    auto it = headers.find(lower_name);
    return it == headers.end() ? std::string() : it->second;
  }
};

struct HttpResponse {
  int status = 200;
  std::string content_type = "text/plain; charset=utf-8";
  std::string body;
  std::vector<std::pair<std::string, std::string>> headers;  // e.g. Set-Cookie, Location
  // Set: stream this file (root/rel, symlinks resolved, kept inside root) instead of `body`.
  std::optional<std::pair<std::string, std::string>> file;
  static HttpResponse Text(int status, std::string body);
  static HttpResponse Json(int status, std::string body);
  static HttpResponse File(std::string root, std::string rel);
  static HttpResponse Redirect(std::string location);  // 303 See Other
};

// Who may call a route: anyone, or only with the admin bearer token (401/404/429 otherwise,
// decided by the network layer), or the admin only when free play is off (replays).
enum class RouteAuth { kPublic, kAdmin, kAdminUnlessFreePlay };

// A handler answers through `reply`, now or later, from any thread, exactly once.
using HttpReply = std::function<void(HttpResponse)>;
using HttpHandler = std::function<void(const HttpRequest&, HttpReply)>;
using SyncHttpHandler = std::function<HttpResponse(const HttpRequest&)>;

struct Route {
  std::string method;   // "GET" (also answers HEAD) or "POST"
  std::string pattern;  // "/a/b", "/study/{id}", "/static/*" (a trailing * takes the rest)
  RouteAuth auth = RouteAuth::kPublic;
  HttpHandler handler;
};

class RouteTable {
 public:
  void Add(Route route);
  void Get(std::string pattern, SyncHttpHandler handler, RouteAuth auth = RouteAuth::kPublic);
  void Post(std::string pattern, SyncHttpHandler handler, RouteAuth auth = RouteAuth::kPublic);
  struct Match {
    const Route* route = nullptr;  // null: no route for this method
    bool path_known = false;        // some route has this path (405 rather than 404)
    std::map<std::string, std::string> params;
  };
  Match Find(std::string_view method, std::string_view path) const;
  size_t size() const { return routes_.size(); }

 private:
  std::vector<Route> routes_;
};

// The query string's parameters, percent-decoded ('+' is a space); nullopt if it is malformed
// (bad escapes, a key given twice).
std::optional<std::map<std::string, std::string>> ParseQuery(std::string_view query);
// The value of cookie `name` in a Cookie header, or "".
std::string CookieValue(std::string_view cookie_header, std::string_view name);

}  // namespace goat::server
