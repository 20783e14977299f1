#include "client/results/where.h"

#include <cctype>
#include <cstdlib>

#include "absl/strings/ascii.h"
#include "absl/strings/str_join.h"
#include "absl/strings/strip.h"

namespace mtmarl::ctl {

struct WhereExpr::Node {
  enum Kind { kAnd, kOr, kNot, kCompare, kTrue } kind = kTrue;
  std::shared_ptr<const Node> left, right;
  std::string field;
  std::string op;  // == != < <= > >= ~ in notin
  std::vector<nlohmann::json> values;
};

namespace {

using Node = WhereExpr::Node;

struct Token {
  enum Kind {
    kWord,
    kString,
    kNumber,
    kOp,
    kLParen,
    kRParen,
    kComma,
    kEnd
  } kind;
  std::string text;
  double number = 0;
  size_t pos = 0;
};

bool IsWordChar(char c) {
  return std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '.' ||
         c == '-' || c == '/' || c == ':' || c == '+';
}

absl::StatusOr<std::vector<Token>> Tokenize(const std::string& s) {
  std::vector<Token> out;
  size_t i = 0;
  while (i < s.size()) {
    const char c = s[i];
    if (std::isspace(static_cast<unsigned char>(c))) {
      ++i;
      continue;
    }
    Token t;
    t.pos = i;
    if (c == '(' || c == ')' || c == ',') {
      t.kind = c == '('   ? Token::kLParen
               : c == ')' ? Token::kRParen
                          : Token::kComma;
      t.text = std::string(1, c);
      ++i;
    } else if (c == '\'' || c == '"') {
      const size_t end = s.find(c, i + 1);
      if (end == std::string::npos) {
        return absl::InvalidArgumentError(
            "--where: unterminated string at column " + std::to_string(i + 1));
      }
      t.kind = Token::kString;
      t.text = s.substr(i + 1, end - i - 1);
      i = end + 1;
    } else if (c == '=' || c == '!' || c == '<' || c == '>' || c == '~' ||
               c == '&' || c == '|') {
      std::string op(1, c);
      if (i + 1 < s.size()) {
        const std::string two = s.substr(i, 2);
        if (two == "==" || two == "!=" || two == "<=" || two == ">=" ||
            two == "&&" || two == "||") {
          op = two;
        }
      }
      if (op == "&" || op == "|") {
        return absl::InvalidArgumentError("--where: '" + op + "' at column " +
                                          std::to_string(i + 1) +
                                          " (did you mean '" + op + op + "'?)");
      }
      t.kind = Token::kOp;
      t.text = op == "=" ? "==" : op;
      i += op.size();
    } else if (IsWordChar(c)) {
      size_t j = i;
      while (j < s.size() && IsWordChar(s[j])) ++j;
      t.text = s.substr(i, j - i);
      char* end = nullptr;
      const double v = std::strtod(t.text.c_str(), &end);
      if (end != nullptr && *end == '\0' && !t.text.empty() &&
          (std::isdigit(static_cast<unsigned char>(t.text[0])) ||
           t.text[0] == '-' || t.text[0] == '+' || t.text[0] == '.')) {
        t.kind = Token::kNumber;
        t.number = v;
      } else {
        t.kind = Token::kWord;
      }
      i = j;
    } else {
      return absl::InvalidArgumentError(
          std::string("--where: unexpected character '") + c + "' at column " +
          std::to_string(i + 1));
    }
    out.push_back(std::move(t));
  }
  Token end;
  end.kind = Token::kEnd;
  end.pos = s.size();
  out.push_back(end);
  return out;
}

class Parser {
 public:
  explicit Parser(std::vector<Token> tokens) : tokens_(std::move(tokens)) {}

  absl::StatusOr<std::shared_ptr<const Node>> ParseAll() {
    auto node = ParseOr();
    if (!node.ok()) return node;
    if (Peek().kind != Token::kEnd)
      return Error("unexpected '" + Peek().text + "'");
    return node;
  }

 private:
  const Token& Peek() const { return tokens_[pos_]; }
  const Token& Next() {
    return tokens_[pos_ < tokens_.size() - 1 ? pos_++ : pos_];
  }
  bool IsKeyword(const Token& t, const char* word) const {
    return t.kind == Token::kWord && absl::AsciiStrToLower(t.text) == word;
  }
  absl::Status Error(const std::string& what) const {
    return absl::InvalidArgumentError("--where: " + what + " at column " +
                                      std::to_string(Peek().pos + 1));
  }

  absl::StatusOr<std::shared_ptr<const Node>> ParseOr() {
    auto left = ParseAnd();
    if (!left.ok()) return left;
    std::shared_ptr<const Node> node = *left;
    while (IsKeyword(Peek(), "or") ||
           (Peek().kind == Token::kOp && Peek().text == "||")) {
      Next();
      auto right = ParseAnd();
      if (!right.ok()) return right;
      auto n = std::make_shared<Node>();
      n->kind = Node::kOr;
      n->left = node;
      n->right = *right;
      node = n;
    }
    return node;
  }

  absl::StatusOr<std::shared_ptr<const Node>> ParseAnd() {
    auto left = ParseNot();
    if (!left.ok()) return left;
    std::shared_ptr<const Node> node = *left;
    while (IsKeyword(Peek(), "and") ||
           (Peek().kind == Token::kOp && Peek().text == "&&")) {
      Next();
      auto right = ParseNot();
      if (!right.ok()) return right;
      auto n = std::make_shared<Node>();
      n->kind = Node::kAnd;
      n->left = node;
      n->right = *right;
      node = n;
    }
    return node;
  }

  absl::StatusOr<std::shared_ptr<const Node>> ParseNot() {
    if (IsKeyword(Peek(), "not") ||
        (Peek().kind == Token::kOp && Peek().text == "!")) {
      Next();
      auto inner = ParseNot();
      if (!inner.ok()) return inner;
      auto n = std::make_shared<Node>();
      n->kind = Node::kNot;
      n->left = *inner;
      return std::shared_ptr<const Node>(n);
    }
    return ParsePrimary();
  }

  absl::StatusOr<nlohmann::json> ParseValue() {
    const Token& t = Peek();
    if (t.kind == Token::kNumber) {
      Next();
      return nlohmann::json(t.number);
    }
    if (t.kind == Token::kString || t.kind == Token::kWord) {
      Next();
      return nlohmann::json(t.text);
    }
    return Error(t.kind == Token::kEnd
                     ? "missing value"
                     : "expected a value, got '" + t.text + "'");
  }

  absl::StatusOr<std::shared_ptr<const Node>> ParsePrimary() {
    if (Peek().kind == Token::kLParen) {
      Next();
      auto inner = ParseOr();
      if (!inner.ok()) return inner;
      if (Peek().kind != Token::kRParen) return Error("missing ')'");
      Next();
      return inner;
    }
    if (Peek().kind != Token::kWord) {
      return Error(Peek().kind == Token::kEnd
                       ? "missing field name"
                       : "expected a field name, got '" + Peek().text + "'");
    }
    auto n = std::make_shared<Node>();
    n->kind = Node::kCompare;
    n->field = Next().text;
    bool negated_in = false;
    if (IsKeyword(Peek(), "not")) {
      Next();
      negated_in = true;
      if (!IsKeyword(Peek(), "in")) return Error("expected 'in' after 'not'");
    }
    if (IsKeyword(Peek(), "in")) {
      Next();
      n->op = negated_in ? "notin" : "in";
      if (Peek().kind != Token::kLParen)
        return Error("expected '(' after 'in'");
      Next();
      while (true) {
        auto v = ParseValue();
        if (!v.ok()) return v.status();
        n->values.push_back(*v);
        if (Peek().kind == Token::kComma) {
          Next();
          continue;
        }
        if (Peek().kind == Token::kRParen) {
          Next();
          break;
        }
        return Error("expected ',' or ')' in the 'in' list");
      }
      return std::shared_ptr<const Node>(n);
    }
    if (Peek().kind != Token::kOp || Peek().text == "!" ||
        Peek().text == "&&" || Peek().text == "||") {
      return Error(
          "expected a comparison (==, !=, <, <=, >, >=, ~, in) after '" +
          n->field + "'");
    }
    n->op = Next().text;
    auto v = ParseValue();
    if (!v.ok()) return v.status();
    n->values.push_back(*v);
    return std::shared_ptr<const Node>(n);
  }

  std::vector<Token> tokens_;
  size_t pos_ = 0;
};

std::optional<double> AsNumber(const nlohmann::json& v) {
  if (v.is_number()) return v.get<double>();
  if (v.is_boolean()) return v.get<bool>() ? 1.0 : 0.0;
  if (v.is_string()) {
    const std::string s = v.get<std::string>();
    char* end = nullptr;
    const double d = std::strtod(s.c_str(), &end);
    if (!s.empty() && end != nullptr && *end == '\0') return d;
  }
  return std::nullopt;
}

std::string AsText(const nlohmann::json& v) {
  if (v.is_string()) return v.get<std::string>();
  if (v.is_boolean()) return v.get<bool>() ? "true" : "false";
  if (v.is_number_integer()) return std::to_string(v.get<int64_t>());
  return v.dump();
}

// -1, 0, 1.
int Compare(const nlohmann::json& a, const nlohmann::json& b) {
  const auto x = AsNumber(a), y = AsNumber(b);
  if (x && y) return *x < *y ? -1 : (*x > *y ? 1 : 0);
  const std::string s = AsText(a), t = AsText(b);
  return s < t ? -1 : (s > t ? 1 : 0);
}

bool Eval(const Node& n, const FieldLookup& lookup) {
  switch (n.kind) {
    case Node::kTrue:
      return true;
    case Node::kAnd:
      return Eval(*n.left, lookup) && Eval(*n.right, lookup);
    case Node::kOr:
      return Eval(*n.left, lookup) || Eval(*n.right, lookup);
    case Node::kNot:
      return !Eval(*n.left, lookup);
    case Node::kCompare:
      break;
  }
  const std::optional<nlohmann::json> value = lookup(n.field);
  if (!value || value->is_null()) return n.op == "!=" || n.op == "notin";
  if (n.op == "in" || n.op == "notin") {
    bool found = false;
    for (const auto& v : n.values) found = found || Compare(*value, v) == 0;
    return n.op == "in" ? found : !found;
  }
  const nlohmann::json& rhs = n.values[0];
  if (n.op == "~") return AsText(*value).find(AsText(rhs)) != std::string::npos;
  const int c = Compare(*value, rhs);
  if (n.op == "==") return c == 0;
  if (n.op == "!=") return c != 0;
  if (n.op == "<") return c < 0;
  if (n.op == "<=") return c <= 0;
  if (n.op == ">") return c > 0;
  if (n.op == ">=") return c >= 0;
  return false;
}

void CollectFields(const Node& n, std::set<std::string>* out) {
  if (n.kind == Node::kCompare) out->insert(n.field);
  if (n.left) CollectFields(*n.left, out);
  if (n.right) CollectFields(*n.right, out);
}

size_t EditDistance(const std::string& a, const std::string& b) {
  std::vector<size_t> prev(b.size() + 1), cur(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) prev[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    cur[0] = i;
    for (size_t j = 1; j <= b.size(); ++j) {
      cur[j] = std::min(
          {prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (a[i - 1] != b[j - 1])});
    }
    std::swap(prev, cur);
  }
  return prev[b.size()];
}

}  // namespace

std::string ClosestMatch(const std::string& word,
                         const std::vector<std::string>& candidates) {
  std::string best;
  size_t best_d = word.size() / 3 + 2;
  for (const auto& c : candidates) {
    const size_t d = EditDistance(word, c);
    if (d < best_d) {
      best_d = d;
      best = c;
    }
  }
  return best;
}

absl::StatusOr<WhereExpr> WhereExpr::Parse(const std::string& text) {
  WhereExpr expr;
  if (std::string(absl::StripAsciiWhitespace(text)).empty()) {
    expr.root_ = std::make_shared<Node>();
    return expr;
  }
  auto tokens = Tokenize(text);
  if (!tokens.ok()) return tokens.status();
  Parser parser(std::move(*tokens));
  auto root = parser.ParseAll();
  if (!root.ok()) return root.status();
  expr.root_ = *root;
  return expr;
}

bool WhereExpr::Matches(const FieldLookup& lookup) const {
  return root_ == nullptr || Eval(*root_, lookup);
}

std::set<std::string> WhereExpr::Fields() const {
  std::set<std::string> out;
  if (root_) CollectFields(*root_, &out);
  return out;
}

absl::Status WhereExpr::CheckFields(const std::set<std::string>& known) const {
  const std::vector<std::string> candidates(known.begin(), known.end());
  for (const auto& f : Fields()) {
    if (known.count(f)) continue;
    const std::string guess = ClosestMatch(f, candidates);
    return absl::InvalidArgumentError(
        "--where: unknown field '" + f + "'" +
        (guess.empty() ? "" : " (did you mean '" + guess + "'?)") +
        "; fields: " + absl::StrJoin(candidates, ", "));
  }
  return absl::OkStatus();
}

}  // namespace mtmarl::ctl
