"""Stage 1, the language: ``.cir`` text to frozen syntax dataclasses.

:mod:`.sources` (reading text: BOM, line ends), :mod:`.parser` (the stored LALR parser, one-pass
error recovery), :mod:`.ast_builder` (lark's tree -> :mod:`.syntax`), :mod:`.syntax_errors`
(a parse error in words), :mod:`.includes` and :mod:`.statement_store` (the include loader, the
library's parsed statements on disk), :mod:`.units` (unit words, SI suffixes), :mod:`.expr`
(expression trees and the one table of the language's functions).
"""
