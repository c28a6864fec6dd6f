// Small pieces of the HTTP side (internal to server/net): MIME types, safe relative paths and
// contained files, the address key budgets are counted under, X-Forwarded-For.
#pragma once

#include "server/net/beast.h"
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

namespace goat::server {

const char* MimeType(const std::string& path);
// A relative path of plain segments (letters, digits, '-', '_', '.'; no "..", no hidden files).
bool SafeRelativePath(const std::string& p);
// `root / rel` as a regular file whose real path (symlinks resolved) lies inside root's real
// path; empty otherwise.
std::string ContainedFile(const std::filesystem::path& root, const std::string& rel);
bool StartsWith(std::string_view s, std::string_view p);
// The key a client's budgets are counted under: an IPv4 address (also when it arrives IPv4-mapped
// in IPv6), or an IPv6 address's /64 network (one subscriber's usual allocation).
std::string AddressKey(const asio::ip::address& a);
std::string Lower(std::string_view s);
// The client address behind trusted proxies: the right-most X-Forwarded-For entry that is not a
// trusted proxy itself; empty when the header is absent or malformed.
std::string ForwardedFor(std::string_view header, const std::vector<std::string>& trusted);

}  // namespace goat::server
