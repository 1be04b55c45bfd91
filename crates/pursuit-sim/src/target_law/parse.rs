//! The expression parser: recursive descent, emitting the postfix program with constant
//! folding.

#[allow(unused_imports)]
use super::*;

// --- parser (recursive descent, emits postfix with constant folding) ---

pub(super) enum Callee {
    Unary(Func),
    Binary(Binary),
}

pub(super) fn lookup_function(name: &str) -> Option<Callee> {
    use Func::*;
    Some(Callee::Unary(match name {
        "sin" => Sin,
        "cos" => Cos,
        "tan" => Tan,
        "asin" => Asin,
        "acos" => Acos,
        "atan" => Atan,
        "sinh" => Sinh,
        "cosh" => Cosh,
        "tanh" => Tanh,
        "exp" => Exp,
        "ln" | "log" => Ln,
        "log10" => Log10,
        "log2" => Log2,
        "sqrt" => Sqrt,
        "cbrt" => Cbrt,
        "abs" => Abs,
        "atan2" => return Some(Callee::Binary(Binary::Atan2)),
        "pow" => return Some(Callee::Binary(Binary::Pow)),
        _ => return None,
    }))
}

pub(super) fn lookup_constant(name: &str) -> Option<f64> {
    match name {
        "pi" => Some(PI),
        "tau" => Some(TAU),
        "e" => Some(E),
        _ => None,
    }
}

pub(super) struct Parser<'a> {
    pub(super) text: &'a str,
    pub(super) tokens: Vec<Token>,
    pub(super) pos: usize,
    pub(super) out: Vec<Op>,
    pub(super) depth: usize,
    pub(super) open_parens: usize,
}

impl Parser<'_> {
    pub(super) fn peek(&self) -> Token {
        // The token list always ends with `End`, and `pos` never moves past it.
        self.tokens[self.pos.min(self.tokens.len() - 1)]
    }

    pub(super) fn bump(&mut self) -> Token {
        let tok = self.peek();
        if tok.kind != Tok::End {
            self.pos += 1;
        }
        tok
    }

    pub(super) fn column(&self, tok: Token) -> usize {
        column_of(self.text, tok.at)
    }

    pub(super) fn unexpected(&self, expected: &'static str) -> ExprError {
        let tok = self.peek();
        let found = match tok.kind {
            Tok::End => "the end of the expression".to_string(),
            _ => format!("'{}'", self.text.get(tok.at..tok.end).unwrap_or("?")),
        };
        ExprError::Unexpected {
            expected,
            found,
            column: self.column(tok),
        }
    }

    pub(super) fn enter(&mut self, tok: Token) -> Result<(), ExprError> {
        self.depth += 1;
        if self.depth > MAX_EXPR_DEPTH {
            return Err(ExprError::TooDeep {
                max: MAX_EXPR_DEPTH,
                column: self.column(tok),
            });
        }
        Ok(())
    }

    /// expr := term (('+' | '-') term)*
    pub(super) fn expr(&mut self) -> Result<(), ExprError> {
        let start = self.out.len();
        self.term()?;
        loop {
            let op = match self.peek().kind {
                Tok::Plus => Binary::Add,
                Tok::Minus => Binary::Sub,
                _ => return Ok(()),
            };
            self.bump();
            let rhs = self.out.len();
            self.term()?;
            self.emit_binary(op, start, rhs);
        }
    }

    /// term := unary (('*' | '/') unary)*
    pub(super) fn term(&mut self) -> Result<(), ExprError> {
        let start = self.out.len();
        self.unary()?;
        loop {
            let op = match self.peek().kind {
                Tok::Star => Binary::Mul,
                Tok::Slash => Binary::Div,
                _ => return Ok(()),
            };
            self.bump();
            let rhs = self.out.len();
            self.unary()?;
            self.emit_binary(op, start, rhs);
        }
    }

    /// unary := ('-' | '+') unary | power
    pub(super) fn unary(&mut self) -> Result<(), ExprError> {
        let tok = self.peek();
        match tok.kind {
            Tok::Minus | Tok::Plus => {
                self.bump();
                self.enter(tok)?;
                let start = self.out.len();
                self.unary()?;
                self.depth -= 1;
                if tok.kind == Tok::Minus {
                    self.emit_unary(Unary::Neg, start);
                }
                Ok(())
            }
            _ => self.power(),
        }
    }

    /// power := primary (('^' | '**') unary)?   (right-associative through `unary`)
    pub(super) fn power(&mut self) -> Result<(), ExprError> {
        let start = self.out.len();
        self.primary()?;
        let tok = self.peek();
        if tok.kind == Tok::Caret {
            self.bump();
            self.enter(tok)?;
            let rhs = self.out.len();
            self.unary()?;
            self.depth -= 1;
            self.emit_binary(Binary::Pow, start, rhs);
        }
        Ok(())
    }

    /// primary := number | 't' | constant | function '(' args ')' | '(' expr ')'
    pub(super) fn primary(&mut self) -> Result<(), ExprError> {
        let tok = self.peek();
        match tok.kind {
            Tok::Num(v) => {
                self.bump();
                self.out.push(Op::Push(Leaf::Const(v)));
                Ok(())
            }
            Tok::Ident => {
                self.bump();
                let name = self.text.get(tok.at..tok.end).unwrap_or("");
                let called = self.peek().kind == Tok::LParen;
                if name == "t" {
                    self.out.push(Op::Push(Leaf::T));
                    return Ok(());
                }
                if let Some(c) = lookup_constant(name) {
                    self.out.push(Op::Push(Leaf::Const(c)));
                    return Ok(());
                }
                let column = self.column(tok);
                match (lookup_function(name), called) {
                    (Some(callee), true) => self.call(tok, name, callee),
                    (Some(_), false) => Err(ExprError::MissingCall {
                        name: name.to_string(),
                        column,
                    }),
                    (None, true) => Err(ExprError::UnknownFunction {
                        name: name.to_string(),
                        column,
                    }),
                    (None, false) => Err(ExprError::UnknownVariable {
                        name: name.to_string(),
                        column,
                    }),
                }
            }
            Tok::LParen => {
                self.bump();
                self.enter(tok)?;
                self.open_parens += 1;
                self.expr()?;
                self.close(tok, "an operator or ')'")?;
                self.open_parens -= 1;
                self.depth -= 1;
                Ok(())
            }
            Tok::RParen if self.open_parens == 0 => Err(ExprError::UnmatchedParen {
                column: self.column(tok),
            }),
            _ => Err(self.unexpected("a number, 't', a function or '('")),
        }
    }

    /// Expect the `)` matching `open`.
    pub(super) fn close(&mut self, open: Token, expected: &'static str) -> Result<(), ExprError> {
        match self.peek().kind {
            Tok::RParen => {
                self.bump();
                Ok(())
            }
            Tok::End => Err(ExprError::UnclosedParen {
                column: self.column(open),
            }),
            _ => Err(self.unexpected(expected)),
        }
    }

    pub(super) fn call(
        &mut self,
        name_tok: Token,
        name: &str,
        callee: Callee,
    ) -> Result<(), ExprError> {
        let open = self.bump(); // '('
        self.enter(open)?;
        self.open_parens += 1;
        let mut starts = Vec::with_capacity(2);
        if self.peek().kind != Tok::RParen {
            loop {
                starts.push(self.out.len());
                self.expr()?;
                if self.peek().kind == Tok::Comma {
                    self.bump();
                } else {
                    break;
                }
            }
        }
        self.close(open, "an operator, ',' or ')'")?;
        self.open_parens -= 1;
        self.depth -= 1;
        let expected = match callee {
            Callee::Unary(_) => 1,
            Callee::Binary(_) => 2,
        };
        if starts.len() != expected {
            return Err(ExprError::Arity {
                name: name.to_string(),
                column: self.column(name_tok),
                expected,
                found: starts.len(),
            });
        }
        match callee {
            Callee::Unary(f) => self.emit_unary(Unary::Func(f), starts[0]),
            Callee::Binary(b) => self.emit_binary(b, starts[0], starts[1]),
        }
        Ok(())
    }

    /// The constant that the code from `start` to the end of the output computes, if any.
    pub(super) fn constant_from(&self, start: usize) -> Option<f64> {
        match self.out.get(start..) {
            Some([Op::Push(Leaf::Const(c))]) => Some(*c),
            _ => None,
        }
    }

    /// Emit `u` applied to the operand compiled from `start`, folding constants.
    pub(super) fn emit_unary(&mut self, u: Unary, start: usize) {
        if let Some(c) = self.constant_from(start) {
            self.out.truncate(start);
            let v = apply_unary(u, D2::from_re(c)).re;
            self.out.push(Op::Push(Leaf::Const(v)));
        } else {
            self.out.push(Op::Unary(u));
        }
    }

    /// Emit `b` on operands compiled from `lhs..rhs` and `rhs..`, folding constants and using
    /// the constant-operand forms.
    pub(super) fn emit_binary(&mut self, b: Binary, lhs: usize, rhs: usize) {
        let left = if rhs == lhs + 1 {
            match self.out.get(lhs) {
                Some(Op::Push(Leaf::Const(c))) => Some(*c),
                _ => None,
            }
        } else {
            None
        };
        let right = self.constant_from(rhs);
        match (left, right) {
            (Some(a), Some(c)) => {
                self.out.truncate(lhs);
                let v = apply_binary(b, D2::from_re(a), D2::from_re(c)).re;
                self.out.push(Op::Push(Leaf::Const(v)));
            }
            (_, Some(c)) if b != Binary::Atan2 => {
                self.out.truncate(rhs);
                self.out.push(Op::Unary(match b {
                    Binary::Add => Unary::AddC(c),
                    Binary::Sub => Unary::AddC(-c),
                    Binary::Mul => Unary::MulC(c),
                    Binary::Div => Unary::DivC(c),
                    _ => Unary::PowC(c),
                }));
            }
            (Some(a), _) if b != Binary::Atan2 => {
                self.out.remove(lhs);
                self.out.push(Op::Unary(match b {
                    Binary::Add => Unary::AddC(a),
                    Binary::Sub => Unary::CSub(a),
                    Binary::Mul => Unary::MulC(a),
                    Binary::Div => Unary::CDiv(a),
                    _ => Unary::CPow(a),
                }));
            }
            _ => self.out.push(Op::Binary(b)),
        }
    }
}
