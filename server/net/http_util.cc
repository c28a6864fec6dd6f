#include "server/net/http_util.h"

#include <algorithm>
#include <cctype>
#include <cstring>
#include <sstream>

namespace goat::server {

const char* MimeType(const std::string& path) {
  auto ends = [&](const char* ext) {
    size_t n = std::strlen(ext);
    return path.size() >= n && path.compare(path.size() - n, n, ext) == 0;
  };
  if (ends(".html")) return "text/html; charset=utf-8";
  if (ends(".js") || ends(".mjs")) return "text/javascript; charset=utf-8";
  if (ends(".css")) return "text/css; charset=utf-8";
  if (ends(".json")) return "application/json";
  if (ends(".jsonl")) return "application/x-ndjson";
  if (ends(".png")) return "image/png";
  if (ends(".svg")) return "image/svg+xml";
  if (ends(".ico")) return "image/x-icon";
  return "application/octet-stream";
}

// A relative path of plain segments (letters, digits, '-', '_', '.'; no "..", no hidden files).
bool SafeRelativePath(const std::string& p) {
  if (p.empty() || p.size() > 200) return false;
  std::stringstream ss(p);
  std::string seg;
  while (std::getline(ss, seg, '/')) {
    if (seg.empty() || seg[0] == '.') return false;
    for (char c : seg)
      if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == '.'))
        return false;
  }
  return p.back() != '/';
}

// `root / rel` as a regular file whose real path (symlinks resolved) lies inside root's real
// path; empty otherwise.
std::string ContainedFile(const std::filesystem::path& root, const std::string& rel) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path real_root = fs::canonical(root, ec);
  if (ec) return {};
  const fs::path real = fs::canonical(root / rel, ec);
  if (ec || !fs::is_regular_file(real, ec)) return {};
  const std::string r = real_root.string() + "/";
  const std::string f = real.string();
  if (f.compare(0, r.size(), r) != 0) return {};
  return f;
}

bool StartsWith(std::string_view s, std::string_view p) { return s.substr(0, p.size()) == p; }

// The key a client's budgets are counted under: an IPv4 address (also when it arrives IPv4-mapped
// in IPv6), or an IPv6 address's /64 network (one subscriber's usual allocation).
std::string AddressKey(const asio::ip::address& a) {
  if (a.is_v4()) return a.to_string();
  const asio::ip::address_v6 v6 = a.to_v6();
  if (v6.is_v4_mapped()) return asio::ip::make_address_v4(asio::ip::v4_mapped, v6).to_string();
  auto bytes = v6.to_bytes();
  for (size_t i = 8; i < bytes.size(); ++i) bytes[i] = 0;
  return asio::ip::address_v6(bytes).to_string() + "/64";
}

std::string Lower(std::string_view s) {
  std::string out(s);
  for (char& c : out) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

// The client address behind trusted proxies: the right-most X-Forwarded-For entry that is not a
// trusted proxy itself; empty when the header is absent or malformed.
std::string ForwardedFor(std::string_view header, const std::vector<std::string>& trusted) {
  std::vector<std::string> hops;
  std::string cur;
  for (char c : header) {
    if (c == ',') {
      hops.push_back(cur);
      cur.clear();
    } else if (c != ' ' && c != '\t') {
      cur += c;
    }
  }
  hops.push_back(cur);
  for (auto it = hops.rbegin(); it != hops.rend(); ++it) {
    beast::error_code ec;
    auto a = asio::ip::make_address(*it, ec);
    if (ec) return {};
    const std::string norm = AddressKey(a);
    if (std::find(trusted.begin(), trusted.end(), norm) == trusted.end()) return norm;
  }
  return {};
}

}  // namespace goat::server
