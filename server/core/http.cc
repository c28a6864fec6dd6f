#include "server/core/http.h"

namespace goat::server {

HttpResponse HttpResponse::Text(int status, std::string body) {
  HttpResponse r;
  r.status = status;
  r.body = std::move(body);
  return r;
}

HttpResponse HttpResponse::Json(int status, std::string body) {
  HttpResponse r;
  r.status = status;
  r.content_type = "application/json";
  r.body = std::move(body);
  return r;
}

HttpResponse HttpResponse::File(std::string root, std::string rel) {
  HttpResponse r;
  r.file.emplace(std::move(root), std::move(rel));
  return r;
}

HttpResponse HttpResponse::Redirect(std::string location) {
  HttpResponse r;
  r.status = 303;
  r.headers.emplace_back("Location", std::move(location));
  return r;
}

void RouteTable::Add(Route route) { routes_.push_back(std::move(route)); }

void RouteTable::Get(std::string pattern, SyncHttpHandler handler, RouteAuth auth) {
  Add({"GET", std::move(pattern), auth,
       [h = std::move(handler)](const HttpRequest& req, HttpReply reply) { reply(h(req)); }});
}

void RouteTable::Post(std::string pattern, SyncHttpHandler handler, RouteAuth auth) {
  Add({"POST", std::move(pattern), auth,
       [h = std::move(handler)](const HttpRequest& req, HttpReply reply) { reply(h(req)); }});
}

namespace {

std::vector<std::string_view> Segments(std::string_view path) {
  std::vector<std::string_view> out;
  size_t i = 0;
  while (i <= path.size()) {
    size_t j = path.find('/', i);
    if (j == std::string_view::npos) j = path.size();
    if (j > i) out.push_back(path.substr(i, j - i));
    i = j + 1;
  }
  return out;
}

bool Matches(std::string_view pattern, std::string_view path, std::map<std::string, std::string>* params) {
  if (!pattern.empty() && pattern.back() == '*') {
    const std::string_view prefix = pattern.substr(0, pattern.size() - 1);
    if (path.substr(0, prefix.size()) != prefix || path.size() == prefix.size()) return false;
    (*params)["*"] = std::string(path.substr(prefix.size()));
    return true;
  }
  if (pattern.find('{') == std::string_view::npos) return pattern == path;
  const auto p = Segments(pattern), s = Segments(path);
  if (p.size() != s.size() || (path.size() > 1 && path.back() == '/')) return false;
  for (size_t i = 0; i < p.size(); ++i) {
    if (p[i].size() > 2 && p[i].front() == '{' && p[i].back() == '}') {
      (*params)[std::string(p[i].substr(1, p[i].size() - 2))] = std::string(s[i]);
    } else if (p[i] != s[i]) {
      return false;
    }
  }
  return true;
}

int Hex(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

std::optional<std::string> Decode(std::string_view s) {
  std::string out;
  for (size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '+') {
      out += ' ';
    } else if (s[i] == '%') {
      if (i + 2 >= s.size()) return std::nullopt;
      const int hi = Hex(s[i + 1]), lo = Hex(s[i + 2]);
      if (hi < 0 || lo < 0) return std::nullopt;
      out += static_cast<char>(hi * 16 + lo);
      i += 2;
    } else {
      out += s[i];
    }
  }
  return out;
}

}  // namespace

RouteTable::Match RouteTable::Find(std::string_view method, std::string_view path) const {
  Match m;
  const std::string_view want = method == "HEAD" ? std::string_view("GET") : method;
  for (const Route& r : routes_) {
    std::map<std::string, std::string> params;
    if (!Matches(r.pattern, path, &params)) continue;
    m.path_known = true;
    if (r.method == want) {
      m.route = &r;
      m.params = std::move(params);
      return m;
    }
  }
  return m;
}

std::optional<std::map<std::string, std::string>> ParseQuery(std::string_view query) {
  std::map<std::string, std::string> out;
  size_t i = 0;
  while (i < query.size()) {
    size_t j = query.find('&', i);
    if (j == std::string_view::npos) j = query.size();
    const std::string_view pair = query.substr(i, j - i);
    i = j + 1;
    if (pair.empty()) continue;
    const size_t eq = pair.find('=');
    auto key = Decode(pair.substr(0, eq));
    auto value = eq == std::string_view::npos ? std::optional<std::string>("") : Decode(pair.substr(eq + 1));
    if (!key || !value || key->empty()) return std::nullopt;
    if (!out.emplace(std::move(*key), std::move(*value)).second) return std::nullopt;
  }
  return out;
}

std::string CookieValue(std::string_view header, std::string_view name) {
  size_t i = 0;
  while (i < header.size()) {
    size_t j = header.find(';', i);
    if (j == std::string_view::npos) j = header.size();
    std::string_view item = header.substr(i, j - i);
    i = j + 1;
    while (!item.empty() && item.front() == ' ') item.remove_prefix(1);
    const size_t eq = item.find('=');
    if (eq != std::string_view::npos && item.substr(0, eq) == name) return std::string(item.substr(eq + 1));
  }
  return "";
}

}  // namespace goat::server
